"""`lcb sim oracle`, `lcb sim render`, `lcb data generate` (registration stays import-light)."""
from __future__ import annotations

import argparse
import json
import time


def _families(name: str, num_blocks: int = 8) -> list[str]:
    """'all', 'lt5' (the paper's five), one family, or a comma list of those."""
    from sim_bridge.constants import FAMILIES, LT5

    out: list[str] = []
    for part in name.split(","):
        part = part.strip()
        if part == "all":
            # reasoning needs a partner of the same colour or shape: the 8-block set only
            out += [f for f in FAMILIES if num_blocks == 8 or f != "reasoning"]
        elif part == "lt5":
            out += list(LT5)
        elif part in FAMILIES:
            out.append(part)
        else:
            raise ValueError(f"unknown family {part!r}; valid: all, lt5, {', '.join(FAMILIES)}")
    return list(dict.fromkeys(out))


def run_oracle(families, episodes: int, seed: int, num_blocks: int = 8, routes: str = "all") -> dict:
    """Expert success per family: {family: {episodes, successes, success_rate, mean_steps}}."""
    from sim_bridge.oracle import run_expert_episode
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=num_blocks, render=False))
    results = {}
    for family in families:
        recs = [run_expert_episode(env, family, s, routes=routes) for s in range(seed, seed + episodes)]
        k = sum(r.success for r in recs)
        results[family] = {"episodes": episodes, "successes": k, "success_rate": k / episodes,
                           "mean_steps": sum(r.steps for r in recs) / episodes}
    env.close()
    return results


def format_table(results: dict, key: str = "family") -> str:
    lines = [f"| {key} | episodes | successes | success rate | mean steps |", "|---|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | {r['episodes']} | {r['successes']} | {r['success_rate']:.2f} | {r['mean_steps']:.1f} |")
    return "\n".join(lines)


def report_oracle(results: dict, seconds: float, json_path: str | None, key: str = "family") -> int:
    """Print the oracle table (both robots) and write its JSON."""
    print(format_table(results, key))
    print(f"({seconds:.1f} s)")
    if json_path:
        with open(json_path, "w") as f:
            json.dump(results, f, indent=1)
    return 0


def report_generate(stats: dict, seconds: float, out) -> int:
    """Print what a dataset generation run wrote (both robots)."""
    rate = stats["steps"] / seconds if stats["written"] else 0.0
    print(f"wrote {stats['written']} episodes ({stats['successes']} successful, {stats['steps']} steps), "
          f"skipped {stats['skipped']} already present, {seconds:.1f} s, {rate:.0f} steps/s -> {out}")
    return 0


def cmd_oracle(args) -> int:
    if args.robot == "panda":
        from sim_bridge.panda.cli import oracle
        return oracle(args)
    try:
        families = _families(args.family, args.num_blocks)
    except ValueError as exc:
        print(exc)
        return 2
    start = time.perf_counter()
    results = run_oracle(families, args.episodes, args.seed, args.num_blocks, args.expert_routes)
    return report_oracle(results, time.perf_counter() - start, args.json)


def cmd_render(args) -> int:
    from sim_bridge.oracle import run_expert_episode
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig
    from sim_bridge.render import save_episode

    if args.robot == "panda":
        from sim_bridge.panda.cli import render
        args.task = args.family
        return render(args)

    try:
        (family,) = _families(args.family)
    except ValueError as exc:
        print(exc if args.family != "all" else "render takes one family, not 'all'")
        return 2
    env = PushingEnv(PushingEnvConfig(num_blocks=args.num_blocks))
    record = run_expert_episode(env, family, args.seed, record=True, routes=args.expert_routes)
    out = save_episode(record, args.out)
    print(f"{family} seed {args.seed}: {record.instruction!r} -> "
          f"{'success' if record.success else 'failure'} in {record.steps} steps; wrote {out}")
    return 0


def cmd_generate(args) -> int:
    if args.robot == "panda":
        from sim_bridge.panda.cli import generate as generate_panda
        return generate_panda(args)
    from sim_bridge.dataset import generate, parse_image_size

    try:
        families = _families(args.family, args.num_blocks)
        size = parse_image_size(args.image_size)
    except ValueError as exc:
        print(exc)
        return 2
    start = time.perf_counter()
    stats = generate(args.out, families, args.episodes, args.seed, workers=args.workers,
                     image_size=size, num_blocks=args.num_blocks, action_noise=args.action_noise,
                     routes=args.expert_routes, sort_unnamed=args.sort_unnamed)
    return report_generate(stats, time.perf_counter() - start, args.out)


def _common(p: argparse.ArgumentParser, family_default=None, routes_default: str = "all") -> None:
    p.add_argument("--robot", choices=("pushing", "panda"), default="pushing",
                   help="pushing: Language-Table tabletop (2-D); panda: 7-DoF arm, CALVIN convention")
    p.add_argument("--family", "--task", dest="family", required=family_default is None,
                   default=family_default,
                   help="task family, 'all', or a comma list (pushing: block_to_block, ..., sort, or "
                        "'lt5' for the paper's five; panda: a task name such as open_drawer)")
    p.add_argument("--seed", type=int, default=0, help="first episode seed")
    p.add_argument("--num-blocks", type=int, default=8, choices=(4, 8), help="block set")
    p.add_argument("--expert-routes", choices=("all", "named"), default=routes_default,
                   help="pushing experts plan routes around every block ('all', the oracle benchmark) or "
                        "only the blocks the task names ('named', what the policy imitates); "
                        f"default {routes_default}")


def register(top, groups) -> None:
    sim, data = groups["sim"], groups["data"]
    p = sim.add_parser("oracle", help="run the scripted experts and print per-family success")
    _common(p, "all")
    p.add_argument("--episodes", type=int, default=50, help="episodes per family")
    p.add_argument("--json", default=None, help="also write the results as JSON here")
    p.set_defaults(func=cmd_oracle)

    p = sim.add_parser("render", help="an expert episode as a GIF or PNG strip with its instruction")
    _common(p)
    p.add_argument("--out", required=True, help="output path ending in .gif or .png")
    p.set_defaults(func=cmd_render)

    p = data.add_parser("generate", help="write expert demonstration episodes (parallel, resumable)")
    _common(p, routes_default="named")
    p.add_argument("--episodes", type=int, required=True, help="episodes per family")
    p.add_argument("--out", required=True, help="dataset directory")
    p.add_argument("--workers", type=int, default=2, help="parallel worker processes")
    p.add_argument("--image-size", default="160x90", help="stored image size WxH (pushing)")
    p.add_argument("--static-size", type=int, default=100, help="panda: stored static camera size (square)")
    p.add_argument("--gripper-size", type=int, default=84, help="panda: stored gripper camera size (square)")
    p.add_argument("--action-noise", type=float, default=0.0,
                   help="std of Gaussian noise added to executed expert actions (pushing: metres; panda: "
                        "action input units, motion only); labels stay clean")
    from sim_bridge.constants import SORT_UNNAMED

    p.add_argument("--sort-unnamed", choices=SORT_UNNAMED, default="cheapest",
                   help="sort episodes whose request names no corners: the expert uses the cheapest "
                        "assignment (the benchmark's) or a fixed colour-to-corner map "
                        "(sim_bridge.constants.SORT_FIXED_ASSIGNMENT; planner training data)")
    p.set_defaults(func=cmd_generate)
