"""How well does the pushing policy's block detector see the board? (The planner's object tokens.)

    python benchmarks/block_detection.py [--checkpoint DIR] [--episodes 40] [--seed 3]

On the first frame of `lcb eval` reasoning episodes (8 blocks), `PolicyModel.block_slot_xy` under
the object tokens' fixed instruction (planner/object_tokens.REFERENCE_INSTRUCTION) is compared
with the simulator's block positions: the detection error per block (cm), and how often the block
the detections put nearest the task's corner is the block the task means (the first hop of the
reasoning task). Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402


def main(argv=None) -> int:
    import numpy as np
    import torch

    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.planner.object_tokens import REFERENCE_INSTRUCTION
    from lcb_ros.policy import DEFAULT_CHECKPOINT, PolicyModel, PolicyRunner
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge import constants as C
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="policy directory")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--seed", type=int, default=3, help="base seed of the lcb eval episodes")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    policy = PolicyModel.from_pretrained(args.checkpoint).eval()
    batcher = PolicyRunner(policy)   # resizes the frame exactly as the runner does
    reference = torch.as_tensor(TextEncoder.load().encode_one(REFERENCE_INSTRUCTION))[None]
    env = PushingEnv(PushingEnvConfig(num_blocks=8, max_steps=200))
    cfg = EvalConfig(families=("reasoning",), episodes=args.episodes, seed=args.seed)
    t0, errors, right = time.perf_counter(), [], 0
    try:
        for i in range(args.episodes):
            obs = env.reset(seed=cfg.seed_for("reasoning", i), family="reasoning")
            truth = env.block_slots()                                           # (8, 2) m
            batcher.reset()
            rgb = batcher._prepare(obs)["rgb"]                                  # (1, H, W, 3) uint8
            with torch.no_grad():
                slots = policy.block_slot_xy(rgb, reference)[0]                  # (8, 2) normalised
            xy = (slots * policy.aux_std[:2] + policy.aux_mean[:2]).numpy()
            errors.append(np.linalg.norm(xy - truth, axis=1))
            corner = np.asarray(C.CORNERS[env.task_info.goal["corner"]])
            right += C.BLOCKS_8[int(np.linalg.norm(xy - corner, axis=1).argmin())] == env.task_info.goal["block"]
    finally:
        env.close()
    cm = np.concatenate(errors) * 100
    res = {"checkpoint": args.checkpoint, "episodes": args.episodes, "seed": args.seed,
           "reference_instruction": REFERENCE_INSTRUCTION, "error_cm_mean": float(cm.mean()),
           "error_cm_p90": float(np.percentile(cm, 90)), "error_cm_max": float(cm.max()),
           "nearest_to_corner_right": right / args.episodes, "wall_s": round(time.perf_counter() - t0, 1)}
    shown = Path(args.checkpoint).resolve()
    shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
    md = (f"`python benchmarks/block_detection.py --episodes {args.episodes} --seed {args.seed}`; policy "
          f"`{shown}`, under \"{REFERENCE_INSTRUCTION}\", first frames of reasoning episodes.\n\n"
          "| blocks | error mean (cm) | p90 | max | nearest to the task's corner = the task's block |\n|---|---|---|---|---|\n"
          f"| {len(cm)} | {res['error_cm_mean']:.2f} | {res['error_cm_p90']:.2f} | {res['error_cm_max']:.1f} | "
          f"{res['nearest_to_corner_right']:.2f} |\n")
    print(md)
    print("saved", *save("block_detection", res, md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
