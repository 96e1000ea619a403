"""One planner training step (forward + LM loss + backward) with the vocabulary projection on the
labelled positions only, against the full (B, T, V) logits, timed alternately in one run.

    python benchmarks/planner_train_step.py [--checkpoint DIR] [--batch 8] [--tokens 560] [--reply 130]
                                            [--steps 4] [--threads 2] [--name planner_train_step]

labelled  LCBPlanner.forward(..., labels, need_logits=False): what `lcb train lcb` runs since the
          change; logits only where a label is (the reply), loss over them.
full      the same forward with need_logits=True and the loss from all T-1 positions' logits, as
          training ran before.
The batch is B rows of T tokens (the longest sort rows of the copy_left form are about 560, their
reply about 130: docs/results.md, "Sort"): random token ids from the tokenizer's vocabulary, the
image placeholders where the planner expects them, and the last R tokens of each row labelled. The
two losses must agree (the JSON holds both). Writes benchmarks/results/NAME.{json,md} with the
machine and commit; JSON keys labelled_p50_s, full_p50_s, full_over_labelled_p50.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_latency import RESULTS, git_commit, machine_info  # noqa: E402


def batch(planner, rows: int, tokens: int, reply: int, seed: int = 0) -> dict:
    import torch

    from lcb_ros.planner.prompting import IGNORE

    cfg, g = planner.config, torch.Generator().manual_seed(seed)
    ids = torch.randint(0, planner.base_vocab, (rows, tokens), generator=g)              # (B, T)
    ids[:, 8:8 + cfg.num_image_tokens] = planner.image_id                                # after a short header
    labels = torch.full_like(ids, IGNORE)
    labels[:, -reply:] = ids[:, -reply:]
    images = torch.rand(rows, 3, cfg.image_height, cfg.image_width, generator=g)        # (B, 3, H, W)
    return {"input_ids": ids, "attention_mask": torch.ones_like(ids), "labels": labels, "images": images}


def step_seconds(planner, b: dict, labelled: bool) -> tuple[float, float]:
    import torch.nn.functional as F

    from lcb_ros.planner.prompting import IGNORE

    planner.zero_grad(set_to_none=True)
    t0 = time.perf_counter()
    out = planner(b["input_ids"], b["attention_mask"], b["images"], b["labels"], need_logits=not labelled)
    if labelled:
        loss = out["lm_loss"]
    else:
        logits = out["logits"][:, :-1].float()                                           # (B, T-1, V)
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), b["labels"][:, 1:].reshape(-1),
                               ignore_index=IGNORE)
    loss.backward()
    return time.perf_counter() - t0, float(loss.detach())


def parse_step_args(argv, description: str, name: str, steps: int):
    """The options both planner-step benchmarks take (this one and planner_checkpointing.py), checked."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--checkpoint", default=None, help="a planner directory (default: a fresh default planner)")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--tokens", type=int, default=560)
    ap.add_argument("--reply", type=int, default=130)
    ap.add_argument("--steps", type=int, default=steps, help="timed steps per path, after one untimed each")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--name", default=name)
    args = ap.parse_args(argv)
    for flag in ("batch", "tokens", "reply", "steps", "threads"):
        if getattr(args, flag) < 1:
            raise SystemExit(f"--{flag} must be >= 1, got {getattr(args, flag)}")
    if args.reply >= args.tokens - 40:
        raise SystemExit(f"--reply must leave room for the prompt: {args.reply} of --tokens {args.tokens}")
    return args


def training_planner(args):
    """The planner of --checkpoint (or a fresh default one) in training mode, on --threads threads."""
    import torch

    from lcb_ros.planner.configuration_planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    planner = LCBPlanner.from_pretrained(args.checkpoint) if args.checkpoint else LCBPlanner.build(PlannerConfig())
    planner.train()
    if planner.config.object_tokens and not planner.detector_loaded:
        raise SystemExit(f"{args.checkpoint} has object tokens but no detector weights")
    return planner


def main(argv=None) -> dict:
    args = parse_step_args(argv, __doc__.splitlines()[0], "planner_train_step", steps=4)
    import json

    planner = training_planner(args)
    b = batch(planner, args.batch, args.tokens, args.reply)
    times = {"labelled": [], "full": []}
    losses = {}
    for i in range(args.steps + 1):
        for path in ("labelled", "full") if i % 2 == 0 else ("full", "labelled"):   # alternate who goes first
            seconds, losses[path] = step_seconds(planner, b, path == "labelled")
            if i:
                times[path].append(seconds)
    result = {"config": vars(args), "labelled_p50_s": float(np.median(times["labelled"])),
              "full_p50_s": float(np.median(times["full"])), "times_s": times, "losses": losses}
    result["full_over_labelled_p50"] = result["full_p50_s"] / result["labelled_p50_s"]
    payload = {"benchmark": args.name, "commit": git_commit(("lcb_ros/planner", "benchmarks/planner_train_step.py")),
               "machine": machine_info(args.threads), **result}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(payload, indent=1))
    md = (f"# {args.name}\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} · {args.threads} threads · "
          f"batch {args.batch} × {args.tokens} tokens, {args.reply} labelled\n\n"
          "| path | step p50 (s) | LM loss |\n|---|---|---|\n"
          f"| logits on labelled positions (training now) | {result['labelled_p50_s']:.2f} | {losses['labelled']:.4f} |\n"
          f"| full (B, T, V) logits (before) | {result['full_p50_s']:.2f} | {losses['full']:.4f} |\n\n"
          f"full / labelled: **{result['full_over_labelled_p50']:.2f}×** (p50 over {args.steps} alternating steps each)\n")
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
