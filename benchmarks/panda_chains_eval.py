"""Panda chains (CALVIN protocol): each method's success for 1..5 in a row and average length, in-process,
with the scripted experts on the same chain seeds as the same-run baseline.

    python benchmarks/panda_chains_eval.py --checkpoint /work/data/panda_e/ckpt --chains 100 --workers 2
    python benchmarks/panda_chains_eval.py --checkpoint NEW --baseline lcb_ros/checkpoints/panda --chains 100

With --baseline, the same methods also run with that checkpoint on the same chains, and the JSON
gets each method's average length as a ratio against it (`vs_baseline`).

Writes results/panda_chains_eval.{json,md} (or --name). Every number comes from this run: the
methods through lcb_ros.evaluation.chains (`lcb eval --robot panda --chains N`), the experts
through sim_bridge.panda.oracle.run_expert_chain on the same seeds.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_common import RESULTS, machine_info  # noqa: E402

OWN_PATHS = ["lcb_ros/evaluation/chains.py", "lcb_ros/policy", "sim_bridge/panda", "benchmarks/panda_chains_eval.py"]


def git_commit() -> str:
    from lcb_ros.host_info import git_commit as commit_of

    return commit_of(OWN_PATHS, Path(__file__).resolve().parent)


def expert_chains(seeds) -> dict:
    from lcb_ros.evaluation.chains import summarise_chains
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
    from sim_bridge.panda.oracle import run_expert_chain

    env = PandaEnv(PandaEnvConfig(render=False))
    t0 = time.perf_counter()
    chains = [{"seed": s, "subtasks": [{"task": t, "success": ok} for t, ok in run_expert_chain(env, s)]}
              for s in seeds]
    env.close()
    out = summarise_chains(chains)
    out["throughput"] = {"wall_seconds": round(time.perf_counter() - t0, 1)}
    return out


def table(results: dict, methods) -> str:
    lines = ["| method | chains | 1 | 2 | 3 | 4 | 5 | avg. len. |", "|---|---|---|---|---|---|---|---|"]
    for m in methods:
        r = results[m]
        rows = " | ".join(f"{r['success_in_a_row'][str(k)]:.2f}" for k in range(1, 6))
        lines.append(f"| {m} | {r['chains']} | {rows} | {r['average_length']:.2f} |")
    return "\n".join(lines)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True, help="dir with policy/ (panda) [+ planner/ for lcb]")
    p.add_argument("--methods", default="oracle-language", help="comma list of oracle-language, lcb")
    p.add_argument("--chains", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--max-steps", type=int, default=360)
    p.add_argument("--instructions", default="templated", choices=("templated", "paraphrase"))
    p.add_argument("--baseline", default=None, help="another checkpoint dir, same methods and chains, same run")
    p.add_argument("--name", default="panda_chains_eval")
    args = p.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lcb_ros.evaluation.chains import ChainEvalConfig, evaluate_chains

    cfg = ChainEvalConfig(chains=args.chains, seed=args.seed, workers=args.workers, max_steps=args.max_steps,
                          instructions=args.instructions)
    methods = [m for m in args.methods.split(",") if m]
    load_before = os.getloadavg()
    results = evaluate_chains(cfg, methods, Path(args.checkpoint))
    shown = list(methods)
    if args.baseline:
        base = evaluate_chains(cfg, methods, Path(args.baseline))
        results["vs_baseline"], results["baseline_checkpoint"] = {}, args.baseline
        for m in methods:
            results[f"{m} (baseline)"] = base[m]
            shown.append(f"{m} (baseline)")
            results["vs_baseline"][m] = round(results[m]["average_length"] / max(base[m]["average_length"], 1e-9), 3)
    results["scripted-expert"] = expert_chains([cfg.seed_for(i) for i in range(cfg.chains)])
    shown.append("scripted-expert")
    ckpt_notes = {}
    summary = Path(args.checkpoint) / "policy" / "summary.json"
    if summary.is_file():
        ckpt_notes = json.loads(summary.read_text())
    # results' own "commit" watches all of lcb_ros; this one only the files the chains run, and wins
    payload = {**results, "benchmark": args.name, "commit": git_commit(), "machine": machine_info(),
               "load_average_before": [round(x, 2) for x in load_before],
               "load_average_after": [round(x, 2) for x in os.getloadavg()],
               "command": "python benchmarks/panda_chains_eval.py " + " ".join(sys.argv[1:]),
               "policy_training": ckpt_notes}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(payload, indent=1))
    per_task = ["| task | " + " | ".join(shown) + " |", "|---|" + "---|" * len(shown)]
    tasks = sorted({t for m in shown for t in results[m]["per_task"]})
    for t in tasks:
        cells = [f"{results[m]['per_task'][t]['successes']}/{results[m]['per_task'][t]['attempts']}"
                 if t in results[m]["per_task"] else "–" for m in shown]
        per_task.append(f"| {t} | " + " | ".join(cells) + " |")
    md = (f"# {args.name}\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} × "
          f"{payload['machine']['cores']} · load {payload['load_average_before'][0]}\n\n"
          f"`{payload['command']}`\n\n{table(results, shown)}\n\n"
          + (f"Baseline: `{args.baseline}`; average length / baseline's: "
             + ", ".join(f"{m} {r:.2f}" for m, r in results["vs_baseline"].items()) + "\n\n" if args.baseline else "")
          + "Per task (successes / attempts inside chains):\n\n"
          + "\n".join(per_task) + "\n")
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
