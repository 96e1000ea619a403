"""The frozen-LLM baseline's time per instruction: the cached few-shot prefix against `generate`.

    python benchmarks/writer_latency.py [--boards 10] [--threads 1] [--name writer_latency]

cached    `FewShotInstructionWriter.write`: the system and few-shot turns prefilled once, their KV
          cache reused and cut back after each call, greedy decoding to the end of the turn.
generate  `model.generate(do_sample=False)` on the whole prompt each time: what the writer did
          before the cache.
The boards are the evaluation's own (the benchmark seeds of each LT5 family, the simulator's scene
text and request); the two are timed alternately on each board, and their instructions must be
equal (the JSON counts the boards where they differ). Writes benchmarks/results/NAME.{json,md}
with the machine and commit; JSON keys cached_p50_ms, generate_p50_ms, speedup_p50.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_latency import RESULTS, git_commit, machine_info, pct  # noqa: E402

LT5 = ("block_to_block", "block_next_to_block", "separate", "block_to_relative_location",
       "block_to_absolute_location")


def boards(n: int) -> list[tuple[str, str]]:
    """(scene text, request) of the first n benchmark episodes, taken from the five families in turn."""
    from lcb_ros.evaluation.loop import EvalConfig
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    cfg, env, out = EvalConfig(), PushingEnv(PushingEnvConfig(num_blocks=8)), []
    try:
        for i in range(n):
            family = LT5[i % len(LT5)]
            env.reset(seed=cfg.seed_for(family, i // len(LT5)), family=family)
            out.append((env.describe_scene(), env.task_info.instruction))
    finally:
        env.close()
    return out


def generate_write(writer, scene: str, request: str) -> str:
    import torch

    from lcb_ros.evaluation.text_writers import instruction_line

    ids = writer.prompt_ids(scene, request)
    with torch.inference_mode():
        out = writer.model.generate(torch.tensor([ids]), attention_mask=torch.ones(1, len(ids), dtype=torch.long),
                                    max_new_tokens=writer.max_new_tokens, do_sample=False,
                                    pad_token_id=writer.tokenizer.pad_token_id)
    reply = writer.tokenizer.decode(out[0, len(ids):], skip_special_tokens=True)
    return instruction_line(reply)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--boards", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--name", default="writer_latency")
    args = ap.parse_args(argv)
    if args.boards < 1:
        raise SystemExit(f"--boards must be >= 1, got {args.boards}")
    import torch

    from lcb_ros.evaluation.text_writers import FewShotInstructionWriter

    torch.set_num_threads(args.threads)
    writer = FewShotInstructionWriter()
    cases = boards(args.boards)
    writer.reset(None, cases[0][0])
    writer.write(None, cases[0][1])           # the prefix is prefilled here, outside the timing
    cached_ms, generate_ms, differ, prompt_tokens = [], [], 0, []
    for scene, request in cases:
        writer.reset(None, scene)
        t0 = time.perf_counter()
        a = writer.write(None, request)
        t1 = time.perf_counter()
        b = generate_write(writer, scene, request)
        t2 = time.perf_counter()
        cached_ms.append(1e3 * (t1 - t0))
        generate_ms.append(1e3 * (t2 - t1))
        differ += a != b
        prompt_tokens.append(len(writer.prompt_ids(scene, request)))
    c, g = pct(cached_ms), pct(generate_ms)
    result = {"benchmark": args.name, "commit": git_commit(("lcb_ros/evaluation/text_writers.py",
                                                            "benchmarks/writer_latency.py")),
              "machine": machine_info(args.threads), "boards": args.boards,
              "prefix_tokens": len(writer._prefix[0]), "prompt_tokens_mean": float(np.mean(prompt_tokens)),
              "cached_p50_ms": c["p50"], "cached_p95_ms": c["p95"],
              "generate_p50_ms": g["p50"], "generate_p95_ms": g["p95"],
              "speedup_p50": g["p50"] / c["p50"], "instructions_differ": differ}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(result, indent=1))
    md = (f"# {args.name}\n\ncommit `{result['commit']}` · {result['machine']['cpu']} · "
          f"{args.threads} thread(s) · {args.boards} boards, timed alternately\n\n"
          "| frozen-LLM writer | p50 ms | p95 ms |\n|---|---|---|\n"
          f"| cached few-shot prefix | {c['p50']:.0f} | {c['p95']:.0f} |\n"
          f"| `generate` on the whole prompt | {g['p50']:.0f} | {g['p95']:.0f} |\n\n"
          f"Speed-up at p50: {result['speedup_p50']:.2f}×; prefix {result['prefix_tokens']} of "
          f"{result['prompt_tokens_mean']:.0f} prompt tokens on average; instructions that differ: "
          f"{differ} of {args.boards}.\n\n"
          f"Command: `python benchmarks/writer_latency.py --boards {args.boards} --threads {args.threads}`\n")
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return result


if __name__ == "__main__":
    main()
