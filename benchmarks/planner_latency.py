"""Planner time-to-latent: short and full modes vs a naive baseline, measured in the same run.

    python benchmarks/planner_latency.py [--checkpoint DIR] [--runs 20] [--threads 1] [--json PATH]

short  `Planner.plan(mode="short")`: cached system prefix, the short reply verified in the prompt's
       forward (no decoding when greedy agrees), z_ACT from that forward.
full   `Planner.plan(mode="full")`: greedy decoding on the KV cache until <ACT>, one forward of <ACT>.
naive  what a first implementation does: `model.generate(...)` for the whole reply from the whole
       prompt (system turn included, no prefix cache), then a separate full forward of prompt + reply
       to read the <ACT> state. Same merged weights, same greedy decoding.
Writes benchmarks/results/planner_latency[_bf16][_tN].{json,md} (or --name NAME.{json,md}; and --json PATH); JSON keys short_p50_ms,
full_p50_ms, naive_p50_ms. Targets: short p50 <= 100 ms, naive/short >= 6.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
REQUESTS = ["Can you push the red moon to the blue cube?", "Please move the green star to the top left corner.",
            "Can you control the robot to slide the yellow pentagon slightly up?",
            "Could you put the blue cube next to the red pentagon?"]


def git_commit(paths=("lcb_ros/planner", "benchmarks/planner_latency.py")) -> str:
    """HEAD, with "+dirty" when the files the measurement depends on (`paths`) have changes."""
    from lcb_ros.host_info import git_commit as commit_of

    return commit_of(paths, ROOT)


def machine_info(threads: int) -> dict:
    import torch

    from lcb_ros.host_info import cpu_model

    return {"cpu": cpu_model(), "cores": os.cpu_count(), "torch_threads": threads, "torch": torch.__version__,
            "load_avg_1m": os.getloadavg()[0], "python": platform.python_version()}


def pct(ms: list[float]) -> dict:
    return {"p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95)), "n": len(ms)}


def naive_time_to_latent(planner, image, conversation) -> tuple[float, bool]:
    """generate() the reply from the full prompt, then one full forward of prompt + reply."""
    import torch

    from lcb_ros.planner.inference import image_to_tensor
    from lcb_ros.planner.prompting import encode, prompt_parts

    cfg = planner.config
    t0 = time.perf_counter()
    pixels = image_to_tensor(image, cfg.image_width, cfg.image_height)
    parts = prompt_parts(planner.tokenizer, cfg.full_system_prompt, conversation, planner.model.image_texts(pixels)[0])
    ids = torch.tensor([encode(planner.tokenizer, parts.prefix_text + parts.rest_text)])
    with torch.inference_mode():
        embeds = planner.model.embed(ids, pixels).to(planner.dtype)
        reply = planner.llm.generate(inputs_embeds=embeds, attention_mask=torch.ones_like(ids), do_sample=False,
                                     max_new_tokens=cfg.max_new_tokens, pad_token_id=planner.eos_id,
                                     eos_token_id=planner.eos_id)[0]
        full = torch.cat([ids[0], reply]).unsqueeze(0)
        embeds = planner.model.embed(full, pixels).to(planner.dtype)
        out = planner.llm(inputs_embeds=embeds, attention_mask=torch.ones_like(full), output_hidden_states=True)
        act = (full[0] == planner.act_id).nonzero()
        if len(act):
            planner.model.z_from_hidden(out.hidden_states[-1][0, act[0, 0]].float())
    return 1e3 * (time.perf_counter() - t0), bool(len(act))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default=None, help="planner directory (default: the shipped one)")
    parser.add_argument("--runs", type=int, default=20, help="timed calls per mode")
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a busy 2-core box)")
    parser.add_argument("--dtype", choices=("float32", "bfloat16"), default=None,
                        help="override the checkpoint's inference_dtype")
    parser.add_argument("--json", default=None, help="also write the JSON here")
    parser.add_argument("--name", default=None, help="results file stem under benchmarks/results "
                        "(default: planner_latency[_bf16][_tN])")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    from lcb_ros.planner.inference import DEFAULT_PLANNER_DIR, Planner

    torch.set_num_threads(args.threads)
    overrides = {"inference_dtype": args.dtype} if args.dtype else {}
    planner = Planner.from_pretrained(args.checkpoint or DEFAULT_PLANNER_DIR, **overrides)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (180, 320, 3), dtype=np.uint8)
    results, acted = {}, {}
    for name in ("short", "full", "naive"):
        times, acts = [], []
        for i in range(args.warmup + args.runs):
            conv = [{"role": "user", "content": REQUESTS[i % len(REQUESTS)]}]
            if name == "naive":
                ms, act = naive_time_to_latent(planner, image, conv)
            else:
                r = planner.plan(image, conv, mode=name)
                ms, act = r.timings["total_ms"], r.z_act is not None
            if i >= args.warmup:
                times.append(ms)
                acts.append(act)
        results[name], acted[name] = pct(times), float(np.mean(acts))
        print(f"{name:6s} p50 {results[name]['p50']:8.1f} ms  p95 {results[name]['p95']:8.1f} ms  "
              f"<ACT> emitted {acted[name]:.2f}", flush=True)
    payload = {"benchmark": "planner_latency", "commit": git_commit(), "machine": machine_info(args.threads),
               "checkpoint": str(args.checkpoint or DEFAULT_PLANNER_DIR), "runs": args.runs,
               "inference_dtype": planner.config.inference_dtype,
               "short_p50_ms": results["short"]["p50"], "short_p95_ms": results["short"]["p95"],
               "full_p50_ms": results["full"]["p50"], "full_p95_ms": results["full"]["p95"],
               "naive_p50_ms": results["naive"]["p50"], "naive_p95_ms": results["naive"]["p95"],
               "naive_over_short": results["naive"]["p50"] / results["short"]["p50"],
               "act_emitted": acted, "targets": {"short_p50_ms": 100, "naive_over_short": 6}}
    print(f"naive / short = {payload['naive_over_short']:.1f}x")
    RESULTS.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=1)
    # one file pair per setting, so a bf16 or 2-thread run does not overwrite the default one
    stem = args.name or "planner_latency" + ("_bf16" if args.dtype == "bfloat16" else "") + \
        (f"_t{args.threads}" if args.threads != 1 else "")
    (RESULTS / f"{stem}.json").write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    m = payload["machine"]
    rows = "\n".join(f"| {n} | {results[n]['p50']:.1f} | {results[n]['p95']:.1f} | {acted[n]:.2f} |" for n in results)
    (RESULTS / f"{stem}.md").write_text(
        f"# planner_latency\n\ncommit `{payload['commit']}` · {m['cpu']} × {m['cores']} · torch threads "
        f"{m['torch_threads']} · load {m['load_avg_1m']:.1f}\n\n`python benchmarks/planner_latency.py "
        f"--runs {args.runs} --threads {args.threads}" + (f" --dtype {args.dtype}" if args.dtype else "")
        + (f" --checkpoint {args.checkpoint}" if args.checkpoint else "") + "`\n\n| mode | time-to-latent p50 ms | p95 ms | <ACT> rate |\n"
        f"|---|---|---|---|\n{rows}\n\nnaive / short = {payload['naive_over_short']:.1f}×\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
