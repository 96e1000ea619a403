"""How well does the frozen policy fit a demonstration directory when told the true instruction?

    python benchmarks/policy_label_fit.py DIR [DIR ...] [--policy DIR] [--frames 256] [--seed 0] [--name policy_label_fit]

`lcb train lcb` trains z_ACT through the frozen policy (λ1·L_policy). On frames the policy cannot
fit even with the ground-truth instruction's text embedding as its latent, that term pushes z_ACT
away from the instruction's meaning instead of towards it, and a few such frames dominate a batch's
gradient. This reads `--frames` random steps of each directory (seeded), conditions the policy on
each step's own low-level instruction (the oracle-language latent) and reports the policy's loss
per frame: mean, median, p90, max, the share above 5, and the block-selection accuracy (the slot
the policy would push against the block the expert moves). A directory whose instructions name a
block other than the one the expert moves shows up as selection accuracy below 1 and a heavy tail.
Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402

HEAVY = 5.0  # per-frame loss counted as "cannot fit" (the shipped policy's LT5 median is below 0.1)


def fit_stats(directory: str, policy, encoder, layout, frames: int, seed: int) -> dict:
    import torch

    ds = layout.step_datasets([directory], policy, encoder)[0]
    rows = np.random.default_rng(seed).choice(len(ds), min(frames, len(ds)), replace=False)
    batch = ds.get_batch(torch.from_numpy(rows))
    batch = layout.policy_inputs({k: v for k, v in batch.items() if k in layout.policy_keys}, policy)
    losses, selected = [], []
    with torch.no_grad():
        for i in range(len(rows)):
            loss, logs = policy({k: v[i:i + 1] for k, v in batch.items()})
            losses.append(float(loss))
            if "select_acc" in logs:
                selected.append(logs["select_acc"])
    losses = np.asarray(losses)
    return {"directory": directory, "frames": int(len(rows)), "mean": float(losses.mean()),
            "median": float(np.median(losses)), "p90": float(np.percentile(losses, 90)),
            "max": float(losses.max()), "share_above_heavy": float((losses > HEAVY).mean()),
            "select_acc": float(np.mean(selected)) if selected else None}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dirs", nargs="+", help="demonstration directories (lcb data generate --out)")
    p.add_argument("--policy", default=str(ROOT / "lcb_ros/checkpoints/default/policy"))
    p.add_argument("--frames", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--name", default="policy_label_fit")
    args = p.parse_args(argv)
    if args.frames < 1:
        raise SystemExit(f"--frames must be >= 1, got {args.frames}")
    import torch

    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import layout_for

    torch.set_num_threads(args.threads)
    layout = layout_for("pushing")
    policy = layout.load_policy(args.policy).eval()
    encoder = TextEncoder.load()
    rows = [fit_stats(d, policy, encoder, layout, args.frames, args.seed) for d in args.dirs]
    shown = Path(args.policy).resolve()
    shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
    lines = [f"`python benchmarks/policy_label_fit.py {' '.join(args.dirs)} --frames {args.frames} --seed {args.seed}`; "
             f"policy `{shown}`, latent = the text embedding of each frame's own instruction.", "",
             f"| directory | frames | mean loss | median | p90 | max | share > {HEAVY:g} | selection accuracy |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        acc = "—" if r["select_acc"] is None else f"{r['select_acc']:.3f}"
        lines.append(f"| {r['directory']} | {r['frames']} | {r['mean']:.3f} | {r['median']:.3f} | {r['p90']:.3f} | "
                     f"{r['max']:.2f} | {r['share_above_heavy']:.3f} | {acc} |")
    md = "\n".join(lines)
    print(md)
    save(args.name, {"config": vars(args), "results": rows}, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
