"""Can the planner read where the blocks are? The first hop of the reasoning task, asked directly.

    python benchmarks/scene_questions.py --planner DIR [--episodes 40] [--seed 3] [--name scene_questions]

On the first frame of the `lcb eval` reasoning episodes (base seed `--seed`; 3 = the validation
seeds docs/architecture.md uses), the planner is asked "Which block is closest to the {corner}?"
in full mode, the question and answer form `--scene-question-prob` trains
(`chat_data.scene_question_sample`: a random corner; boards whose two closest blocks are within
3 cm of each other are skipped). An answer is right when it names the closest block. Reported:
the share right, chance (1 in the blocks on the table), and the share of the most frequent named
block: a planner that does not read the frame names the same block whatever the board.
Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import random
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402


def named_block(text: str, names) -> str | None:
    """The block an answer names first, or None."""
    text = text.lower()
    found = [(text.find(n), n) for n in names if n in text]
    return min(found)[1] if found else None


def main(argv=None) -> int:
    import torch

    from lcb_ros.chat_data import scene_question_sample
    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.planner import Planner
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--planner", required=True, help="planner directory")
    ap.add_argument("--episodes", type=int, default=40, help="reasoning episodes whose first frame is asked about")
    ap.add_argument("--seed", type=int, default=3, help="base seed of the lcb eval episodes")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--name", default="scene_questions", help="results file stem")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    planner = Planner.from_pretrained(args.planner)
    env = PushingEnv(PushingEnvConfig(num_blocks=8))
    cfg = EvalConfig(families=("reasoning",), episodes=args.episodes, seed=args.seed)
    rng = random.Random(args.seed)
    rows, t0 = [], time.perf_counter()
    try:
        for i in range(args.episodes):
            obs = env.reset(seed=cfg.seed_for("reasoning", i), family="reasoning")
            blocks = env.block_positions()
            sample = scene_question_sample(blocks, rng)
            if sample is None:
                continue
            question, answer = (turn["content"] for turn in sample.conversation)
            reply = planner.plan(obs.rgb, [{"role": "user", "content": question}], mode="full").text
            rows.append({"seed": cfg.seed_for("reasoning", i), "question": question,
                         "closest": named_block(answer, blocks), "named": named_block(reply, blocks), "reply": reply})
    finally:
        env.close()
    if not rows:
        raise SystemExit("no board had a clear closest block: ask about more episodes")
    wall = time.perf_counter() - t0
    right = sum(r["named"] == r["closest"] for r in rows) / len(rows)
    top, top_n = Counter(r["named"] for r in rows).most_common(1)[0]
    chance = 1 / len(env.block_names)
    md = (f"`python benchmarks/scene_questions.py --planner {args.planner} --episodes {args.episodes} --seed {args.seed}`; "
          f"{len(rows)} questions, {wall:.0f} s.\n\n"
          "| questions | closest block named | chance | most frequent answer (share) |\n|---|---|---|---|\n"
          f"| {len(rows)} | {right:.2f} | {chance:.2f} | {top} ({top_n / len(rows):.2f}) |\n")
    print(md)
    paths = save(args.name, {"planner": args.planner, "episodes": args.episodes, "seed": args.seed,
                             "questions": len(rows), "right": right, "chance": chance,
                             "most_frequent": {"block": top, "share": top_n / len(rows)}, "rows": rows}, md)
    print("saved", *paths)
    return 0


if __name__ == "__main__":
    sys.exit(main())
