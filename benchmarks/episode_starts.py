"""How did policy_node answer the first frame of each episode in `lcb eval --ros` bags?

At an episode switch the bridge sends the new instruction and status, then the first frame. The
policy should answer that frame with a hold (the latent in force was planned for the last
episode's instruction) or under a latent for the new instruction, never with a push toward the
last episode's goal. Each bag's first action after its instruction is sorted into:
- `moved_other`: it moved, and the newest latent before it was planned for another instruction;
- `held`: zero motion;
- `moved_own`: it moved under a latent for this episode's instruction.
The episode bags of `lcb eval --ros` hold all three topics (the carried-over latent included).

    python benchmarks/episode_starts.py runs/eval_ros/run_003/bags [more bag dirs] [--name episode_starts]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
KINDS = ("moved_other", "held", "moved_own")


def first_action(bag: Path) -> dict | None:
    """The bag's first action after its instruction, sorted into one of KINDS; None without one."""
    from lcb_msgs_py import latent
    from lcb_ros import bags

    instruction = newest = None
    for topic, _, log_ns, msg in bags.iter_messages(bag, ["instruction", "planner/act_latent", "action"]):
        if topic == "instruction":
            instruction = latent.instruction_id(msg.data)
        elif topic == "planner/act_latent":
            newest = latent.latent_from_msg(msg)
        elif instruction is not None:
            moved = (msg.vector.x, msg.vector.y) != (0.0, 0.0)
            own = newest is not None and newest.instruction_id == instruction
            kind = "held" if not moved else "moved_own" if own else "moved_other"
            return {"bag": bag.name, "kind": kind, "log_s": log_ns / 1e9,
                    "action": [msg.vector.x, msg.vector.y]}
    return None


def main() -> int:
    from lcb_ros import bags
    from lcb_ros.host_info import git_commit

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="directories of episode bags (runs/eval_ros/run_NNN/bags)")
    ap.add_argument("--name", default="episode_starts")
    args = ap.parse_args()
    results = {}
    for run in args.runs:
        rows = [r for r in map(first_action, bags.find_bags(run)) if r is not None]
        if not rows:
            print(f"no episode bags with an instruction and an action under {run!r}")
            return 2
        counts = {k: sum(r["kind"] == k for r in rows) for k in KINDS}
        results[run] = {"episodes": len(rows), **counts, "moved": [r for r in rows if r["kind"] != "held"]}
        print(f"{run}: {counts['moved_other']} of {len(rows)} first actions moved under another "
              f"instruction's latent, {counts['held']} held, {counts['moved_own']} moved under their own")
    sha = git_commit(["lcb_ros/nodes", "sim_bridge/node.py", "benchmarks/episode_starts.py"], ROOT)
    command = "python benchmarks/episode_starts.py " + " ".join(sys.argv[1:])
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(
        {"benchmark": args.name, "commit": sha, "command": command, "runs": results}, indent=1))
    lines = [f"# {args.name}", "", f"`{command}` at commit `{sha}`. The bags do not record the commit that made "
             "them; `lcb eval --ros --json` does.", "", "| bags | episodes | moved under another instruction's latent | held | "
             "moved under its own |", "|---|---|---|---|---|"]
    lines += [f"| {run} | {r['episodes']} | {r['moved_other']} | {r['held']} | {r['moved_own']} |"
              for run, r in results.items()]
    (RESULTS / f"{args.name}.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / args.name}.{{json,md}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
