"""A planner training step with and without activation checkpointing, alternately in one run: time
and the activations kept for the backward pass.

    python benchmarks/planner_checkpointing.py [--checkpoint DIR] [--batch 8] [--tokens 560] [--reply 130]
                                               [--steps 3] [--threads 2] [--name planner_checkpointing]

plain         LCBPlanner.forward + LM loss + backward as `lcb train lcb` runs it by default.
checkpointed  the same with `--activation-checkpointing` (LCBPlanner.enable_activation_checkpointing):
              each decoder layer is run again in the backward pass instead of keeping its activations.
Kept bytes are the tensors autograd holds from the forward for the backward, weights excluded
(counted with torch.autograd.graph.saved_tensors_hooks): what grows with batch × tokens and makes up
most of a training process's memory; a checkpointed step also holds one layer's recomputed
activations at a time during the backward, not counted. The batch is planner_train_step.py's (the
longest sort rows). The two losses must agree (the JSON holds both). Writes
benchmarks/results/NAME.{json,md} with the machine and commit; JSON keys plain_p50_s,
checkpointed_p50_s, checkpointed_over_plain_p50, plain_kept_bytes, checkpointed_kept_bytes,
kept_ratio.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_latency import RESULTS, git_commit, machine_info  # noqa: E402
from planner_train_step import batch, parse_step_args, training_planner  # noqa: E402


def step(planner, b: dict) -> tuple[float, float, int]:
    """(seconds, LM loss, bytes of non-weight tensors kept for the backward)."""
    import torch

    weights = {p.data_ptr() for p in planner.parameters()}
    kept = []

    def pack(t):
        if t.data_ptr() not in weights:
            kept.append(t.numel() * t.element_size())
        return t

    planner.zero_grad(set_to_none=True)
    t0 = time.perf_counter()
    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = planner(b["input_ids"], b["attention_mask"], b["images"], b["labels"], need_logits=False)
    out["lm_loss"].backward()
    return time.perf_counter() - t0, float(out["lm_loss"].detach()), sum(kept)


def set_checkpointing(planner, on: bool) -> None:
    from lcb_ros.planner.modeling_planner import _base_model

    if on:
        planner.enable_activation_checkpointing()
        return
    base = _base_model(planner.llm)
    (getattr(base, "activation_checkpointing_disable", None) or base.gradient_checkpointing_disable)()


def main(argv=None) -> dict:
    args = parse_step_args(argv, __doc__.splitlines()[0], "planner_checkpointing", steps=3)
    planner = training_planner(args)
    b = batch(planner, args.batch, args.tokens, args.reply)
    times, losses, kept = {"plain": [], "checkpointed": []}, {}, {}
    for i in range(args.steps + 1):
        for path in ("plain", "checkpointed") if i % 2 == 0 else ("checkpointed", "plain"):   # alternate who goes first
            set_checkpointing(planner, path == "checkpointed")
            seconds, losses[path], kept[path] = step(planner, b)
            if i:
                times[path].append(seconds)
    if not np.isclose(losses["plain"], losses["checkpointed"], rtol=1e-5):
        raise SystemExit(f"the two paths disagree on the loss: {losses}")
    result = {"config": vars(args), "plain_p50_s": float(np.median(times["plain"])),
              "checkpointed_p50_s": float(np.median(times["checkpointed"])), "times_s": times, "losses": losses,
              "plain_kept_bytes": kept["plain"], "checkpointed_kept_bytes": kept["checkpointed"]}
    result["checkpointed_over_plain_p50"] = result["checkpointed_p50_s"] / result["plain_p50_s"]
    result["kept_ratio"] = kept["checkpointed"] / kept["plain"]
    payload = {"benchmark": args.name,
               "commit": git_commit(("lcb_ros/planner", "benchmarks/planner_checkpointing.py")),
               "machine": machine_info(args.threads), **result}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(payload, indent=1))
    gib = 2 ** 30
    md = (f"# {args.name}\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} · {args.threads} threads · "
          f"batch {args.batch} × {args.tokens} tokens, {args.reply} labelled · "
          f"{args.checkpoint or 'a fresh default planner'}\n\n"
          "| path | step p50 (s) | activations kept for the backward (GiB) | LM loss |\n|---|---|---|---|\n"
          f"| plain (the default) | {result['plain_p50_s']:.2f} | {kept['plain'] / gib:.2f} | {losses['plain']:.4f} |\n"
          f"| `--activation-checkpointing` | {result['checkpointed_p50_s']:.2f} | {kept['checkpointed'] / gib:.2f} | "
          f"{losses['checkpointed']:.4f} |\n\n"
          f"checkpointed / plain: time **{result['checkpointed_over_plain_p50']:.2f}×** (p50 over {args.steps} "
          f"alternating steps each), kept activations **{result['kept_ratio']:.3f}×**\n")
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
