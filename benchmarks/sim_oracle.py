"""Scripted-expert success per task family (8 blocks, 200 steps; sort: its step budget).

    nice -n 10 python benchmarks/sim_oracle.py --episodes 50 --seed 0
    nice -n 10 python benchmarks/sim_oracle.py --episodes 50 --seed 0 --expert-routes named

Targets (issue 2): >= 0.90 on the six basic families and reasoning; >= 0.60 on sort.
Saves benchmarks/results/sim_oracle.{json,md} (sim_oracle_named.* for --expert-routes named, the
experts the policy imitates).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_common import save  # noqa: E402

from sim_bridge.cli import format_table, run_oracle  # noqa: E402
from sim_bridge.constants import FAMILIES  # noqa: E402

TARGETS = {f: (0.60 if f == "sort" else 0.90) for f in FAMILIES}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--expert-routes", choices=("all", "named"), default="all")
    args = ap.parse_args()
    suffix = "" if args.expert_routes == "all" else f" --expert-routes {args.expert_routes}"
    results = {}
    start = time.perf_counter()
    for family in FAMILIES:
        t = time.perf_counter()
        results.update(run_oracle([family], args.episodes, args.seed, routes=args.expert_routes))
        results[family]["target"] = TARGETS[family]
        results[family]["meets_target"] = results[family]["success_rate"] >= TARGETS[family]
        print(f"{family}: {results[family]['success_rate']:.2f} ({time.perf_counter() - t:.0f} s)", flush=True)
    table = format_table(results)
    print(table)
    md = (f"`python benchmarks/sim_oracle.py --episodes {args.episodes} --seed {args.seed}{suffix}` "
          f"(same as `lcb sim oracle --family all --episodes {args.episodes} --seed {args.seed}{suffix}`); "
          f"8 blocks, at most 200 steps (sort: 120 steps per assigned block).\n\n" + table + "\n\n" +
          "targets: " + ", ".join(f"{f} >= {v:.2f}" for f, v in TARGETS.items()) +
          f"; all met: {all(r['meets_target'] for r in results.values())}")
    name = "sim_oracle" if args.expert_routes == "all" else f"sim_oracle_{args.expert_routes}"
    save(name, {"episodes": args.episodes, "seed": args.seed, "expert_routes": args.expert_routes, "results": results,
                        "seconds": time.perf_counter() - start}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
