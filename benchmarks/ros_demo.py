"""How long does `lcb demo` take here, and what does it measure? (README command 1's budget.)

Runs the demo exactly as `lcb demo` does (separate processes, sim time, bags) and saves its
summary plus wall-clock phases: node start-up, per-episode wall time, achieved real-time factor.

    python benchmarks/ros_demo.py [--checkpoint DIR] [--real-time-factor 2]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


def main() -> int:
    from lcb_ros.runtime.demo import DemoConfig, run_demo

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", help="default: the shipped lcb_ros/checkpoints/default")
    ap.add_argument("--real-time-factor", type=float, default=2.0)
    ap.add_argument("--label", default="shipped checkpoint", help="what the checkpoint is, for the table")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="lcb_bench_demo_"))
    code = run_demo(DemoConfig(checkpoint=args.checkpoint, out_dir=str(out), json_path=str(out / "s.json"),
                               real_time_factor=args.real_time_factor))
    if code != 0:
        print(f"demo failed with exit code {code}; logs under {out}")
        return code
    summary = json.loads((out / "s.json").read_text())
    from lcb_ros.host_info import cpu_model

    cpu = cpu_model()
    sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    payload = {"benchmark": "ros_demo", "commit": sha, "label": args.label,
               "machine": {"cpu": cpu, "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]},
               "command": "python benchmarks/ros_demo.py " + " ".join(sys.argv[1:]), "summary": summary}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "ros_demo.json").write_text(json.dumps(payload, indent=1))
    rows = ["| family | success | steps | wall s | policy Hz | planner Hz | latent age mean (s) |", "|---|---|---|---|---|---|---|"]
    for e in summary["episodes"]:
        age = e.get("latent_age_s_mean")
        rows.append(f"| {e['family']} | {e['success']} | {e['steps']} | {e['wall_s']:.1f} | {e.get('policy_hz', 0):.1f} | "
                    f"{e.get('planner_hz', 0):.2f} | {'-' if age is None else f'{age:.2f}'} |")
    md = (f"# ros_demo\n\ncommit `{sha}` · {cpu} × {os.cpu_count()} · load avg {payload['machine']['load_avg_1min']:.1f}"
          f" · `{payload['command']}` · checkpoint: {args.label}\n\n"
          f"Total wall {summary['wall_s']:.1f} s (node start-up {summary['startup_s']:.1f} s); real-time factor "
          f"achieved {summary['real_time_factor_achieved']:.2f} (requested {args.real_time_factor}); success "
          f"{summary['success_rate']:.0%}.\n\n" + "\n".join(rows) + "\n")
    (RESULTS / "ros_demo.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
