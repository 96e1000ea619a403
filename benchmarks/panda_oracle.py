"""Panda scripted experts: per-task success (issue 6 target >= 0.85 each) and 5-task chains.

    python benchmarks/panda_oracle.py [--episodes 20] [--chains 100] [--seed 0]

Runs in the same process:
- the oracle of `lcb sim oracle --robot panda --task all --episodes N` (start states sampled so the
  task's precondition holds; render=False), written in that command's JSON shape to
  benchmarks/results/panda_oracle_tasks.json;
- expert chains (`lcb sim panda-chains`): sampled start state + 5 tasks of distinct categories,
  360 steps per subtask, no reset inside a chain, first failure ends it; success 1..5 in a row,
  average length, and per-task success from the states chains produce.
Saves benchmarks/results/panda_oracle.{json,md}.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_common import RESULTS, save  # noqa: E402


def main(argv=None) -> int:
    from sim_bridge.panda.chain_stats import chain_summary
    from sim_bridge.panda.cli import format_table
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
    from sim_bridge.panda.oracle import run_expert_chain, run_oracle
    from sim_bridge.panda.tasks import TASK_NAMES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20, help="oracle episodes per task")
    ap.add_argument("--chains", type=int, default=100, help="expert chains")
    ap.add_argument("--seed", type=int, default=0, help="first episode / chain seed")
    args = ap.parse_args(argv)

    env = PandaEnv(PandaEnvConfig(render=False))
    t0 = time.perf_counter()
    tasks = run_oracle(TASK_NAMES, args.episodes, args.seed, env=env)
    oracle_s = time.perf_counter() - t0
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "panda_oracle_tasks.json").write_text(json.dumps(tasks, indent=1))
    print(format_table(tasks), flush=True)

    t0 = time.perf_counter()
    chains = [run_expert_chain(env, s) for s in range(args.seed, args.seed + args.chains)]
    chains_s = time.perf_counter() - t0
    env.close()
    summary = chain_summary([[ok for _, ok in c] for c in chains])
    per_task = {}
    for chain in chains:
        for task, ok in chain:
            per_task.setdefault(task, []).append(ok)
    in_chain = {t: {"attempts": len(v), "success_rate": sum(v) / len(v)} for t, v in sorted(per_task.items())}

    worst = min(r["success_rate"] for r in tasks.values())
    rows = " | ".join(f"{summary['success_in_a_row'][str(k)]:.2f}" for k in range(1, 6))
    lines = [f"Oracle: {args.episodes} episodes per task, {len(tasks)} tasks, lowest success rate {worst:.2f} "
             f"(target >= 0.85 for every task) — {oracle_s:.0f} s.", "", format_table(tasks), "",
             f"Expert chains: {args.chains} chains — {chains_s:.0f} s.", "",
             "| method | 1 | 2 | 3 | 4 | 5 | average length |", "|---|---|---|---|---|---|---|",
             f"| scripted expert | {rows} | {summary['average_length']:.2f} |", "",
             "Per-task success inside chains (from the states chains produce):", "",
             "| task | attempts | success rate |", "|---|---|---|"]
    lines += [f"| {t} | {r['attempts']} | {r['success_rate']:.2f} |" for t, r in in_chain.items()]
    lines += ["", "Command: `python benchmarks/panda_oracle.py " + " ".join(argv or sys.argv[1:]) + "`"]
    payload = {"episodes": args.episodes, "tasks": tasks, "chains": {**summary, "per_task": in_chain},
               "chain_detail": [{"seed": args.seed + i, "tasks": [t for t, _ in c], "successes": [ok for _, ok in c]}
                                for i, c in enumerate(chains)],
               "seconds": {"oracle": oracle_s, "chains": chains_s}}
    jpath, mpath = save("panda_oracle", payload, "\n".join(lines))
    print("\n".join(lines[len(format_table(tasks).splitlines()) + 3:]))
    print(f"wrote {jpath}, {mpath}, {RESULTS / 'panda_oracle_tasks.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
