"""Which block does the policy move when z_ACT, not the text embedding, conditions it?

    python benchmarks/latent_choice.py [--checkpoint DIR] [--episodes 50] [--name latent_choice]

On the first frame of the `lcb eval` episodes of the two-block families (block to block, block
next to block), the pushing policy's block-slot choice (its `slots.select` softmax over the 8
blocks) is read for three latents:
- `text`: the text embedding of the ground-truth instruction (what oracle-language feeds);
- `z_act`: the planner's z_ACT for the request, as `lcb eval --methods lcb` builds it;
- `z_act_swapped`: z_ACT for the same request with the two block names swapped (it must choose
  the other block).
It reports how often each choice is the block the task moves, and, in the policy's standardised
latent space (mean squared), z_ACT's error to the text embedding against the distance between an
instruction's embedding and its role swap's. An error larger than that distance is why z_ACT can
move the wrong one of the two named blocks. It also reads the policy's goal head on that frame
(where the named block is and where it must go, metres): how far z_ACT's goal point lies from
the text embedding's, and how often by more than 3 cm (a block-to-block push must end within
5 cm), which is what is left when the choice is right. Saves JSON + a markdown table under
benchmarks/results/.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from goal_reader import GoalReader  # noqa: E402
from sim_common import save  # noqa: E402

FAMILIES = ("block_to_block", "block_next_to_block")
GOAL_MISS_M = 0.03


def swap_names(text: str, a: str, b: str) -> str:
    return text.replace(a, "\0").replace(b, a).replace("\0", b)


def main(argv=None) -> int:
    import numpy as np
    import torch

    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.training.head_fit import slot_choice
    from sim_bridge.constants import BLOCKS_8
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "lcb_ros" / "checkpoints" / "default"),
                    help="directory with planner/ and policy/")
    ap.add_argument("--episodes", type=int, default=50, help="per family")
    ap.add_argument("--families", default=",".join(FAMILIES),
                    help="comma list of families with a moved and a reference block: block_to_block, "
                         "block_next_to_block, reasoning (its request names neither block: no swap)")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the lcb eval episodes (0 = the benchmark's)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--name", default="latent_choice", help="results file stem")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    ckpt = Path(args.checkpoint)
    reader = GoalReader(ckpt)
    policy, encoder = reader.policy, reader.encoder
    if policy.slots is None:
        raise SystemExit(f"policy {ckpt / 'policy'} has no block slots (num_block_slots=0): no choice to read")
    env = PushingEnv(PushingEnvConfig(num_blocks=8, max_steps=200))
    families = tuple(f for f in args.families.split(",") if f)
    unknown = sorted(set(families) - {*FAMILIES, "reasoning"})
    if unknown:
        raise SystemExit(f"--families: {unknown} have no moved/reference block pair")
    cfg = EvalConfig(families=families, episodes=args.episodes, seed=args.seed)

    def standardised(v):
        return policy.standardize_latent(torch.as_tensor(np.asarray(v, np.float32))[None])[0]

    t0 = time.perf_counter()
    results = {}
    try:
        for family in families:
            right = dict.fromkeys(("text", "z_act", "z_act_swapped"), 0)
            error, swap, goal_gap = [], [], []
            for i in range(args.episodes):
                obs = env.reset(seed=cfg.seed_for(family, i), family=family)
                goal, request = env.task_info.goal, env.task_info.instruction
                moved, other = goal["block"], goal["target_block"]
                text = encoder.encode_one(obs.low_level_instruction)
                named = moved in request and other in request   # reasoning requests name neither
                latents = {"text": text, "z_act": reader.z_act(obs, family, request),
                           "z_act_swapped": reader.z_act(obs, family, swap_names(request, moved, other)) if named else None}
                wants = {"text": moved, "z_act": moved, "z_act_swapped": other}
                for key, z in latents.items():
                    if z is not None:
                        choice = int(slot_choice(policy, torch.as_tensor(z, dtype=torch.float32)[None])[0, 0].argmax())
                        right[key] += BLOCKS_8[choice] == wants[key]
                if latents["z_act"] is not None:
                    error.append(float((standardised(latents["z_act"]) - standardised(text)).pow(2).mean()))
                    g_text, g_act = reader.goal(obs, text), reader.goal(obs, latents["z_act"])
                    goal_gap.append(float(np.linalg.norm(g_act[2:] - g_text[2:])))
                swapped_text = encoder.encode_one(swap_names(obs.low_level_instruction, moved, other))
                swap.append(float((standardised(swapped_text) - standardised(text)).pow(2).mean()))
            swapped_any = family != "reasoning"
            results[family] = {"episodes": args.episodes, **{f"{k}_right": v / args.episodes for k, v in right.items()},
                               **({} if swapped_any else {"z_act_swapped_right": None}),
                               "z_act_error": float(np.mean(error)), "role_swap_distance": float(np.mean(swap)),
                               "goal_gap_m_mean": float(np.mean(goal_gap)),
                               "goal_gap_m_p90": float(np.percentile(goal_gap, 90)),
                               "goal_gap_over_3cm": float(np.mean(np.asarray(goal_gap) > GOAL_MISS_M))}
    finally:
        env.close()
    wall = time.perf_counter() - t0

    table = ["| family | text chooses the moved block | z_ACT | z_ACT, names swapped (the other block) | "
             "z_ACT error | role-swap distance | goal point, z_ACT vs text: mean / p90 (cm) | > 3 cm |",
             "|---|---|---|---|---|---|---|---|"]
    for f, r in results.items():
        swapped = "—" if r["z_act_swapped_right"] is None else f"{r['z_act_swapped_right']:.2f}"
        table.append(f"| {f} | {r['text_right']:.2f} | {r['z_act_right']:.2f} | {swapped} | "
                     f"{r['z_act_error']:.3f} | {r['role_swap_distance']:.3f} | "
                     f"{100 * r['goal_gap_m_mean']:.1f} / {100 * r['goal_gap_m_p90']:.1f} | {r['goal_gap_over_3cm']:.2f} |")
    shown = ckpt.resolve().relative_to(ROOT) if ckpt.resolve().is_relative_to(ROOT) else ckpt
    extra = (f" --families {args.families}" if families != FAMILIES else "") + (f" --seed {args.seed}" if args.seed else "")
    md = (f"`python benchmarks/latent_choice.py --checkpoint {shown} --episodes {args.episodes}{extra}`; the first "
          f"frame of the `lcb eval` episodes (seed {args.seed}), {wall:.0f} s.\n\n" + "\n".join(table) +
          "\n\nShare of episodes whose first-frame block-slot choice is the block the task moves (for the "
          "swapped request: the other named block). Errors and distances: mean squared, in the policy's "
          "standardised latent units. Goal point: the policy's goal head on the first frame (where the "
          "named block must go), z_ACT's against the text embedding's.\n")
    print(md)
    paths = save(args.name, {"checkpoint": str(shown), "episodes_per_family": args.episodes,
                             "wall_s": round(wall, 1), "results": results}, md)
    print("saved", *paths)
    return 0


if __name__ == "__main__":
    sys.exit(main())
