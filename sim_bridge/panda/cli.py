"""Panda commands: `lcb sim panda-oracle`, `lcb sim panda-chains`, `lcb sim panda-render`, `lcb data panda-generate`.

`oracle(args)` and `generate(args)` are also what `lcb sim oracle --robot panda` and
`lcb data generate --robot panda` dispatch to. Registration imports nothing heavy.
"""
from __future__ import annotations

import json
import time


def _tasks(name: str) -> list:
    from sim_bridge.panda.tasks import TASK_NAMES

    if name == "all":
        return list(TASK_NAMES)
    names = name.split(",")
    bad = [n for n in names if n not in TASK_NAMES]
    if bad:
        raise ValueError(f"unknown panda task {bad[0]!r}; valid: all, {', '.join(TASK_NAMES)}")
    return names


def format_table(results: dict) -> str:
    from sim_bridge.cli import format_table as table

    return table(results, key="task")


def oracle(args) -> int:
    """Expert success per task; args: task ('all' or comma list), episodes, seed, json."""
    from sim_bridge.panda.oracle import run_oracle

    try:
        tasks = _tasks(getattr(args, "task", None) or getattr(args, "family", "all"))
    except ValueError as exc:
        print(exc)
        return 2
    from sim_bridge.cli import report_oracle

    start = time.perf_counter()
    results = run_oracle(tasks, args.episodes, args.seed)
    return report_oracle(results, time.perf_counter() - start, args.json, key="task")


def chains(args) -> int:
    """Expert chains: success for 1..5 in a row and the average length."""
    from sim_bridge.panda.chain_stats import chain_summary
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
    from sim_bridge.panda.oracle import run_expert_chain

    env = PandaEnv(PandaEnvConfig(render=False))
    start = time.perf_counter()
    outcomes = [run_expert_chain(env, s) for s in range(args.seed, args.seed + args.chains)]
    summary = chain_summary([[ok for _, ok in chain] for chain in outcomes])
    per_task = {}
    for chain in outcomes:
        for task, ok in chain:
            per_task.setdefault(task, []).append(ok)
    summary["per_task"] = {t: {"attempts": len(v), "success_rate": sum(v) / len(v)} for t, v in sorted(per_task.items())}
    summary["chains_detail"] = [{"seed": s, "tasks": [t for t, _ in c], "successes": [ok for _, ok in c]}
                                for s, c in zip(range(args.seed, args.seed + args.chains), outcomes)]
    print(json.dumps({k: v for k, v in summary.items() if k != "chains_detail"}, indent=1))
    print(f"({time.perf_counter() - start:.1f} s)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"method": "scripted-expert", **summary}, f, indent=1)
    return 0


def render(args) -> int:
    """One expert episode as a PNG strip of both cameras."""
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
    from sim_bridge.panda.oracle import run_expert_episode
    from sim_bridge.panda.render import save_strip

    try:
        (task,) = _tasks(args.task)
    except ValueError as exc:
        print(exc if args.task != "all" else "render takes one task, not 'all'")
        return 2
    env = PandaEnv(PandaEnvConfig())
    rec = run_expert_episode(env, task, args.seed, record=True)
    out = save_strip(rec, args.out)
    print(f"{task} seed {args.seed}: {rec.instruction!r} -> {'success' if rec.success else 'failure'} "
          f"in {rec.steps} steps; wrote {out}")
    return 0


def generate(args) -> int:
    """Expert demonstrations for the Panda tasks (format in sim_bridge/panda/dataset.py)."""
    from sim_bridge.panda.dataset import generate as write_all

    try:
        tasks = _tasks(getattr(args, "task", None) or getattr(args, "family", "all"))
    except ValueError as exc:
        print(exc)
        return 2
    start = time.perf_counter()
    try:
        stats = write_all(args.out, tasks, args.episodes, args.seed, workers=args.workers,
                          static_size=getattr(args, "static_size", 100), gripper_size=getattr(args, "gripper_size", 84),
                          action_noise=getattr(args, "action_noise", 0.0))
    except ValueError as exc:
        print(exc)
        return 2
    from sim_bridge.cli import report_generate

    return report_generate(stats, time.perf_counter() - start, args.out)


def register(top, groups) -> None:
    sim, data = groups["sim"], groups["data"]
    p = sim.add_parser("panda-oracle", help="Panda: run the scripted experts, print per-task success")
    p.add_argument("--task", default="all", help="task name, comma list, or 'all'")
    p.add_argument("--episodes", type=int, default=20, help="episodes per task")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.add_argument("--json", default=None, help="also write the results as JSON here")
    p.set_defaults(func=oracle)

    p = sim.add_parser("panda-chains", help="Panda: scripted experts on sampled 5-task chains")
    p.add_argument("--chains", type=int, default=100, help="number of chains")
    p.add_argument("--seed", type=int, default=0, help="first chain seed")
    p.add_argument("--json", default=None, help="also write the summary as JSON here")
    p.set_defaults(func=chains)

    p = sim.add_parser("panda-render", help="Panda: one expert episode as a PNG strip (both cameras)")
    p.add_argument("--task", required=True, help="task name")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", required=True, help="output .png path")
    p.set_defaults(func=render)

    p = data.add_parser("panda-generate", help="Panda: write expert demonstration episodes (parallel, resumable)")
    p.add_argument("--task", default="all", help="task name, comma list, or 'all'")
    p.add_argument("--episodes", type=int, required=True, help="episodes per task")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    p.add_argument("--static-size", type=int, default=100, help="stored static camera side (rendered at 200)")
    p.add_argument("--gripper-size", type=int, default=84, help="stored wrist camera side (rendered at 84)")
    p.add_argument("--action-noise", type=float, default=0.0,
                   help="std of DART noise on the executed motion inputs (the clean expert action is stored)")
    p.set_defaults(func=generate)
