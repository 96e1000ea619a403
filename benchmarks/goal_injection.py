"""Is the pushing policy limited by what it sees or by how it pushes?

    python benchmarks/goal_injection.py [--checkpoint DIR] [--families lt5] [--episodes 20] [--workers 2]
                                        [--name goal_injection]

Runs the oracle-language policy (ground-truth instruction -> text encoder -> policy) on the
`lcb eval` seeds of the families (default: the five LT families) twice in one run:
- `policy`: the goal head's own block and goal points (what `lcb eval` measures);
- `expert`: the scripted expert's exact points given to the policy instead (`PolicyRunner.act(...,
  goal=)`), so only the action head's control is tested.
In the `policy` run it also measures how far the goal head's two points are from the expert's on
the boards the policy itself reaches (each episode's median over the steps where the expert has a
goal, then the median and 90th percentile over the episodes): a family whose instructions mean another place to the policy than to its expert
shows a large goal-point error with a small block-point error.
If `expert` is far above `policy`, perception (image + z -> points) limits the policy; if both are
low, control does. Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402

SOURCES = ("policy", "expert")


def run_shard(job: tuple[str, list[tuple[str, int]]]) -> list[dict]:
    """Episodes (family, seed) with both goal sources, in one process."""
    import numpy as np
    import torch

    from lcb_ros.policy import PolicyRunner
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge.experts import goal_points, make_expert
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    policy_dir, specs = job
    torch.set_num_threads(1)
    encoder = TextEncoder.load()
    runner = PolicyRunner.from_pretrained(policy_dir, num_threads=1, record_goal=True)
    env = PushingEnv(PushingEnvConfig(num_blocks=8, max_steps=200))   # sort keeps its own budget
    rows = []
    try:
        for family, seed in specs:
            for source in SOURCES:
                obs = env.reset(seed=seed, family=family)
                expert = make_expert(family, "named")  # the routes the policy was trained on
                expert.reset(env)
                runner.reset()
                success, steps, errors_mm = False, 0, []
                for steps in range(1, env.max_steps + 1):
                    truth = goal_points(expert, env)
                    goal = truth if source == "expert" else None
                    latent = encoder.encode_one(obs.low_level_instruction)
                    action = runner.act(obs, latent, 0.0, goal=goal).action
                    if source == "policy" and runner.last_goal is not None and np.isfinite(truth).all():
                        errors_mm.append([round(1000 * float(np.linalg.norm(runner.last_goal[k:k + 2] - truth[k:k + 2])))
                                          for k in (0, 2)])                    # block point, goal point
                    obs, _, done, info = env.step(action)
                    success = bool(info.get("success", False))
                    if success or done:
                        break
                row = {"family": family, "seed": seed, "source": source, "success": success, "steps": steps}
                if source == "policy":
                    row["point_errors_mm"] = errors_mm
                rows.append(row)
    finally:
        env.close()
    return rows


def point_error_summary(rows: list[dict]) -> dict:
    """{"block"|"goal": {"median", "p90"} in cm, over the episodes, of each episode's median error},
    or {} without steps. Per episode first: a failed sort episode runs 960 steps, and once one of
    its blocks is stranded the expert moves on to another block while the instruction still names
    that one, so pooled steps would measure that disagreement rather than the goal head."""
    import numpy as np

    medians = np.array([np.median(np.asarray(r["point_errors_mm"], float), axis=0) / 10.0
                        for r in rows if r.get("point_errors_mm")]).reshape(-1, 2)   # (episodes, 2) cm
    if not len(medians):
        return {}
    return {k: {"median": round(float(np.median(medians[:, i])), 2), "p90": round(float(np.percentile(medians[:, i], 90)), 2),
                "episodes": len(medians)} for i, k in enumerate(("block", "goal"))}


def main(argv=None) -> int:
    from lcb_ros.cli_eval import _families
    from lcb_ros.evaluation.loop import EvalConfig, episode_specs
    from lcb_ros.evaluation.stats import mean_rate, summarise
    from lcb_ros.policy import DEFAULT_CHECKPOINT
    from sim_bridge import constants as C

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="policy directory")
    ap.add_argument("--families", default="lt5", type=_families, help="as `lcb eval --families` (default lt5)")
    ap.add_argument("--episodes", type=int, default=20, help="per family")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--name", default="goal_injection", help="results file stem")
    args = ap.parse_args(argv)
    if not (Path(args.checkpoint) / "model.safetensors").exists():
        raise SystemExit(f"no policy checkpoint in {args.checkpoint!r}")

    cfg = EvalConfig(families=args.families, episodes=args.episodes)
    specs = episode_specs(cfg)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        rows = [r for shard in pool.map(run_shard, [(args.checkpoint, specs[i::args.workers])
                                                    for i in range(args.workers)]) for r in shard]
    wall = time.perf_counter() - t0
    results = {}
    for source in SOURCES:
        per_family = summarise([(r["family"], r["success"], r["steps"]) for r in rows if r["source"] == source])
        results[source] = {f: per_family[f].to_json() for f in cfg.families}
        results[source]["mean"] = round(mean_rate(per_family, cfg.families), 4)

    results["point_errors_cm"] = {f: point_error_summary([r for r in rows if r["family"] == f and r["source"] == "policy"])
                                  for f in cfg.families}

    table = ["| family | policy's own goal | expert's goal | goal head's error: block point | goal point |",
             "|---|---|---|---|---|"]
    for f in cfg.families:
        cells = [f"{results[s][f]['success_rate']:.2f} [{results[s][f]['ci95'][0]:.2f}, {results[s][f]['ci95'][1]:.2f}]"
                 for s in SOURCES]
        err = results["point_errors_cm"][f]
        cells += [f"{err[k]['median']:.1f} cm (p90 {err[k]['p90']:.1f})" if err else "–" for k in ("block", "goal")]
        table.append(f"| {f} | " + " | ".join(cells) + " |")
    table.append("| **mean** | " + " | ".join(f"**{results[s]['mean']:.2f}**" for s in SOURCES) + " | | |")
    ckpt = Path(args.checkpoint).resolve()
    shown = ckpt.relative_to(ROOT) if ckpt.is_relative_to(ROOT) else ckpt
    fams = "" if cfg.families == tuple(C.LT5) else f" --families {','.join(cfg.families)}"
    md = (f"`python benchmarks/goal_injection.py --checkpoint {shown}{fams} --episodes {args.episodes}"
          f" --workers {args.workers}`; oracle-language instructions, 8 blocks, <= 200 steps (sort: its budget), the `lcb eval` "
          f"seeds; {wall / 60:.1f} min.\n\n" + "\n".join(table) +
          "\n\nSuccess rate [Wilson 95 %]. \"expert's goal\": the scripted expert's block and goal points "
          "replace the goal head's, so the column measures the action head's control alone. The errors: "
          "distance from the goal head's points to the expert's: each episode's median over its steps where the "
          "expert has a goal (\"own goal\" run), then the median (90th percentile) over the episodes.\n")
    print(md)
    paths = save(args.name, {"checkpoint": str(shown), "families": list(cfg.families), "episodes_per_family": args.episodes,
                             "wall_s": round(wall, 1), "results": results, "episodes": rows}, md)
    print("saved", *paths)
    return 0


if __name__ == "__main__":
    sys.exit(main())
