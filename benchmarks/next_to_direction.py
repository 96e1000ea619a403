"""Does z_ACT tell the policy on which side of the other block to push? (block next to block)

    python benchmarks/next_to_direction.py [--checkpoint DIR] [--episodes 100] [--seed 5]
                                           [--probe-episodes 300] [--results RESULTS.json ...]
                                           [--name next_to_direction]

On the first frame of the `lcb eval` block-next-to-block episodes (`--seed`, as `lcb eval --seed`),
the policy's goal head is read under three kinds of latent:
- `text`: the text embedding of the ground-truth instruction (what oracle-language feeds);
- `z_act`: the planner's z_ACT for the request, as `lcb eval --methods lcb` builds it;
- the text embedding of the same instruction with each of the 8 directions' phrases in place of its
  own ("... to the left of ..." -> "... above ..."), which gives 8 reference goal points.
A latent "names the side right" when its goal point is nearest the reference point of the task's
own direction. It also reports the goal point's distance to the task's target (metres), and a
linear probe: a logistic regression on z_ACT (standardised as the policy sees it) fitted on the
first frames of `--probe-episodes` further episodes, scored on the measured ones. A probe that reads the direction while
the goal head does not says the information is in z_ACT but not where the policy reads it.
With `--results` (an `lcb eval` JSON of the same episodes with oracle-language and lcb) the split
is also given by outcome. Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
from goal_reader import GoalReader  # noqa: E402
from sim_common import save  # noqa: E402

FAMILY = "block_next_to_block"


def probe_accuracy(train_x, train_y, test_x, test_y, classes: int) -> float:
    """Test accuracy of a multinomial logistic regression (weight decay 1e-3, 2,000 Adam steps)."""
    import torch

    x = torch.as_tensor(np.concatenate([train_x, test_x]), dtype=torch.float32)
    y = torch.as_tensor(np.concatenate([train_y, test_y]))
    n = len(train_y)
    mean, std = x[:n].mean(0), x[:n].std(0) + 1e-6
    x = (x - mean) / std
    torch.manual_seed(0)
    w = torch.zeros(x.shape[1], classes, requires_grad=True)
    b = torch.zeros(classes, requires_grad=True)
    opt = torch.optim.Adam([w, b], lr=1e-2)
    for _ in range(2000):
        loss = torch.nn.functional.cross_entropy(x[:n] @ w + b, y[:n]) + 1e-3 * w.pow(2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float(((x[n:] @ w + b).argmax(1) == y[n:]).float().mean())


def main(argv=None) -> int:
    import torch

    from lcb_ros.evaluation.loop import EvalConfig
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig
    from sim_bridge.tasks.basic import NEXT_TO_PHRASES

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "lcb_ros" / "checkpoints" / "default"),
                    help="directory with planner/ and policy/")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=5, help="lcb eval's base seed of the episodes")
    ap.add_argument("--probe-episodes", type=int, default=300,
                    help="further episodes (after the measured ones) whose z_ACT only fits the probe")
    ap.add_argument("--results", nargs="*", default=[],
                    help="lcb eval JSON(s) of these episodes with oracle-language and lcb between them "
                         "(a later file's method replaces an earlier one's)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--name", default="next_to_direction", help="results file stem")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    ckpt = Path(args.checkpoint)
    reader = GoalReader(ckpt)
    policy, encoder = reader.policy, reader.encoder
    outcomes = {}
    if args.results:
        episodes = {}
        for path in args.results:
            episodes.update(json.loads(Path(path).read_text()).get("episodes", {}))
        missing = sorted({"oracle-language", "lcb"} - set(episodes))
        if missing:
            raise SystemExit(f"--results {' '.join(args.results)}: no episodes of {missing}")
        outcomes = {m: {e["seed"]: bool(e["success"]) for e in episodes[m] if e["family"] == FAMILY}
                    for m in ("oracle-language", "lcb")}
    directions = list(NEXT_TO_PHRASES)
    cfg = EvalConfig(families=(FAMILY,), episodes=args.episodes, seed=args.seed)
    env = PushingEnv(PushingEnvConfig(num_blocks=8))

    def goal_point(obs, z) -> np.ndarray:
        return reader.goal(obs, z)[2:]                                     # (2,) goal xy, m

    t0 = time.perf_counter()
    rows, latents = [], []
    try:
        for i in range(args.episodes):
            seed = cfg.seed_for(FAMILY, i)
            obs = env.reset(seed=seed, family=FAMILY)
            info, instruction = env.task_info, obs.low_level_instruction
            direction = info.goal["direction"]
            phrase = next(p for p in sorted(NEXT_TO_PHRASES[direction], key=len, reverse=True) if p in instruction)
            reference = {d: goal_point(obs, encoder.encode_one(instruction.replace(phrase, NEXT_TO_PHRASES[d][0])))
                         for d in directions}
            z = reader.z_act(obs, FAMILY, info.instruction)
            target = env.task.target_xy(env.state())
            row = {"seed": seed, "direction": direction}
            for key, latent in (("text", encoder.encode_one(instruction)), ("z_act", z)):
                g = goal_point(obs, latent)
                row[f"{key}_side"] = min(directions, key=lambda d: float(np.linalg.norm(g - reference[d])))
                row[f"{key}_to_target_m"] = float(np.linalg.norm(g - target))
            row.update({m: outcomes[m].get(seed) for m in outcomes})
            rows.append(row)
            latents.append(policy.standardize_latent(torch.as_tensor(z)[None])[0].numpy())
        probe_x, probe_y = [], []
        for i in range(args.episodes, args.episodes + args.probe_episodes):
            obs = env.reset(seed=cfg.seed_for(FAMILY, i), family=FAMILY)
            z = reader.z_act(obs, FAMILY, env.task_info.instruction)
            probe_x.append(policy.standardize_latent(torch.as_tensor(z)[None])[0].numpy())
            probe_y.append(directions.index(env.task_info.goal["direction"]))
    finally:
        env.close()
    wall = time.perf_counter() - t0

    def summary(subset) -> dict:
        n = len(subset)
        return {"episodes": n, **{f"{k}_side_right": sum(r[f"{k}_side"] == r["direction"] for r in subset) / n
                                  for k in ("text", "z_act")},
                **{f"{k}_to_target_cm": 100 * float(np.mean([r[f"{k}_to_target_m"] for r in subset]))
                   for k in ("text", "z_act")}}

    groups = {"all episodes": rows}
    if outcomes:
        groups.update({
            "LCB failed, oracle-language solved": [r for r in rows if r["oracle-language"] and not r["lcb"]],
            "both solved": [r for r in rows if r["oracle-language"] and r["lcb"]],
            "LCB solved, oracle-language failed": [r for r in rows if r["lcb"] and not r["oracle-language"]]})
    results = {name: summary(g) for name, g in groups.items() if g}
    probe = (probe_accuracy(np.stack(probe_x), probe_y, np.stack(latents),
                            [directions.index(r["direction"]) for r in rows], len(directions))
             if args.probe_episodes else None)

    table = ["| episodes | n | goal on the named side: text / z_ACT | goal to target, cm: text / z_ACT |",
             "|---|---|---|---|"]
    for name, r in results.items():
        table.append(f"| {name} | {r['episodes']} | {r['text_side_right']:.2f} / {r['z_act_side_right']:.2f} | "
                     f"{r['text_to_target_cm']:.1f} / {r['z_act_to_target_cm']:.1f} |")
    shown = ckpt.resolve().relative_to(ROOT) if ckpt.resolve().is_relative_to(ROOT) else ckpt
    extra = (f" --probe-episodes {args.probe_episodes}" if args.probe_episodes != 300 else "") + \
        (f" --results {' '.join(args.results)}" if args.results else "")
    md = (f"`python benchmarks/next_to_direction.py --checkpoint {shown} --episodes {args.episodes} --seed "
          f"{args.seed}{extra}`; the first frame of the `lcb eval` block-next-to-block episodes, {wall:.0f} s.\n\n"
          + "\n".join(table) +
          ("" if probe is None else
           f"\n\nLinear probe of the direction from z_ACT (standardised as the policy sees it), fitted on "
           f"{args.probe_episodes} further episodes' first frames: right on **{probe:.2f}** of the "
           f"{len(rows)} above (chance {1 / len(directions):.2f}).") + "\n\n"
          "Goal on the named side: the policy's goal point (goal head, first frame) is nearest the one the "
          "text embedding of the same instruction gives for the task's own direction, of the 8 directions. "
          "Goal to target: its distance to the middle of the segment the task accepts.\n")
    print(md)
    paths = save(args.name, {"checkpoint": str(shown), "episodes": args.episodes, "seed": args.seed,
                             "wall_s": round(wall, 1), "results": results, "probe_accuracy": probe,
                             "rows": rows}, md)
    print("saved", *paths)
    return 0


if __name__ == "__main__":
    sys.exit(main())
