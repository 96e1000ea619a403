"""ACT reliability, chat retention and z_ACT alignment of a trained planner, on held-out data.

    python benchmarks/act_reliability.py --data HELDOUT_DIR [--checkpoint DIR]
        [--compare NO_REPLAY_DIR] [--threads 1] [--json PATH]

ACT reliability  held-out phrasings (lcb_ros/data/heldout_question_templates.txt, never trained on)
                 x low-level instructions of held-out episodes (>= 100 requests): share with <ACT>
                 (short mode; full mode on --full-subset of them). Held-out general prompts
                 (lcb_ros/data/general_prompts_heldout.txt, >= 30): share with <ACT> (should be ~0).
Chat retention   on those general prompts, cosine similarity (MiniLM sentence embeddings, the
                 project's TextEncoder) between the planner's answer and the base model's own answer
                 under the same system prompt; also the share of answers that start like an action
                 confirmation ("Sure, I will", "I will"). --compare adds the same for a second
                 checkpoint (e.g. trained with --replay-prob 0).
z_ACT alignment  held-out steps in groups of --group distinct instructions: top-1 retrieval of the
                 ground-truth instruction's text embedding by cosine to z_ACT within the group.
Writes benchmarks/results/act_reliability.{json,md}.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_latency import RESULTS, git_commit, machine_info  # noqa: E402

ACTION_STARTS = ("sure, i will", "i will", "sure, <act>", "<act>", "let's move the robot")


def heldout_steps(data_dir: str, seed: int):
    """(image, low-level instruction, family) per held-out episode at a random step."""
    from sim_bridge.dataset import EpisodeDataset

    ds, rng, out = EpisodeDataset(data_dir), np.random.default_rng(seed), []
    for i in range(len(ds)):
        ep = ds[i]
        t = int(rng.integers(len(ep)))
        if ep.family in ("sort",):
            continue
        out.append((np.array(ep.rgb[t]), ep.low_level_instructions[t], ep.family, ep.instruction))
    if not out:
        raise ValueError(f"no usable episodes in {data_dir!r}")
    return out


def chat_metrics(planner, base_answers: dict, encoder, prompts, image) -> dict:
    answers, acted = [], []
    for p in prompts:
        r = planner.plan(image, [{"role": "user", "content": p}], mode="full")
        answers.append(r.text)
        acted.append(r.z_act is not None)
    a = encoder.encode(answers)
    b = encoder.encode([base_answers[p] or "(empty)" for p in prompts])
    cos = (a * b).sum(1)
    action_like = [t.lower().startswith(ACTION_STARTS) for t in answers]
    return {"general_act_rate": float(np.mean(acted)), "retention_cosine_mean": float(cos.mean()),
            "retention_cosine_median": float(np.median(cos)), "action_like_answers": float(np.mean(action_like)),
            "examples": [{"prompt": p, "planner": x, "base": base_answers[p]} for p, x in list(zip(prompts, answers))[:6]]}


def evaluate(directory, steps, prompts, encoder, args) -> dict:
    from lcb_ros.chat_data import heldout_templates, question
    from lcb_ros.planner.inference import Planner
    from lcb_ros.planner.llm_loading import load_causal_lm
    from lcb_ros.planner.replay import cached_answers

    planner = Planner.from_pretrained(directory)
    t0 = time.time()
    templates = heldout_templates()
    unique = sorted({s[1] for s in steps})
    image_of = {s[1]: s[0] for s in steps}
    # every template with every instruction, interleaved so a cap keeps all templates
    pairs = [(t, i) for k in range(len(unique)) for j, t in enumerate(templates)
             for i in [unique[(k + j) % len(unique)]]]
    requests = [] if args.chat_only else [(question(i, t), i) for t, i in pairs][: args.max_requests]
    short = [planner.plan(image_of[i], [{"role": "user", "content": q}], mode="short").z_act is not None
             for q, i in requests]
    full = [planner.plan(image_of[i], [{"role": "user", "content": q}], mode="full").z_act is not None
            for q, i in requests[:: max(1, len(requests) // args.full_subset)][: args.full_subset]]
    base_llm, base_tok = load_causal_lm(planner.config.llm)
    base = cached_answers(planner.config.llm, base_llm, base_tok, prompts,
                          planner.config.full_system_prompt)
    del base_llm
    chat = chat_metrics(planner, base, encoder, prompts, steps[0][0])
    # z_ACT alignment: groups of distinct instructions
    rng = np.random.default_rng(args.seed)
    order = rng.permutation(len(steps))
    hits, groups = [], 0
    for start in range(0, 0 if args.chat_only else len(order) - args.group + 1, args.group):
        group = [steps[j] for j in order[start:start + args.group]]
        texts = [g[1] for g in group]
        zs = [planner.plan(g[0], [{"role": "user", "content": question(g[1], "Can you {i}?")}], mode="short").z_act
              for g in group]
        # a request answered without <ACT> has no latent: it counts as a miss
        z = np.stack([np.full(encoder.dim, np.nan, np.float32) if v is None else v for v in zs])
        g_txt = encoder.encode(texts)
        z = z / np.linalg.norm(z, axis=1, keepdims=True)
        best = np.nan_to_num(z @ g_txt.T, nan=-2.0).argmax(1)
        hits += [zs[k] is not None and texts[b] == texts[k] for k, b in enumerate(best)]
        groups += 1
    return {"checkpoint": str(directory), "actionable_requests": len(requests), "templates": len(templates),
            "instructions": len(unique), "act_rate_short": float(np.mean(short)) if short else float("nan"),
            "act_rate_full": float(np.mean(full)) if full else float("nan"),
            "full_subset": len(full), "general_prompts": len(prompts), **chat,
            "z_top1": float(np.mean(hits)) if hits else None, "z_groups": groups, "z_group_size": args.group,
            "z_chance": 1.0 / args.group, "seconds": time.time() - t0}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="held-out dataset directory (seeds not trained on)")
    parser.add_argument("--checkpoint", default=None, help="planner directory (default: the shipped one)")
    parser.add_argument("--compare", default=None, help="second planner, e.g. trained without replay")
    parser.add_argument("--max-requests", type=int, default=120)
    parser.add_argument("--full-subset", type=int, default=24, help="requests also run in full mode")
    parser.add_argument("--group", type=int, default=8, help="instructions per retrieval group")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chat-only", action="store_true", help="only the general-prompt (retention) part")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", default=None)
    parser.add_argument("--name", default="act_reliability", help="results file stem under benchmarks/results")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    from lcb_ros.chat_data import load_lines
    from lcb_ros.planner.inference import DEFAULT_PLANNER_DIR
    from lcb_ros.text_encoder import TextEncoder

    torch.set_num_threads(args.threads)
    steps = heldout_steps(args.data, args.seed)
    prompts = load_lines("general_prompts_heldout.txt")
    encoder = TextEncoder.load()
    runs = {"main": evaluate(args.checkpoint or DEFAULT_PLANNER_DIR, steps, prompts, encoder, args)}
    if args.compare:
        runs["compare"] = evaluate(args.compare, steps, prompts, encoder, args)
    for name, r in runs.items():
        print(f"[{name}] {r['checkpoint']}\n  <ACT> on {r['actionable_requests']} held-out requests: short "
              f"{r['act_rate_short']:.3f}, full {r['act_rate_full']:.3f} ({r['full_subset']})\n  <ACT> on "
              f"{r['general_prompts']} general prompts: {r['general_act_rate']:.3f}\n  retention cosine mean "
              f"{r['retention_cosine_mean']:.3f}, action-like answers {r['action_like_answers']:.3f}\n  z_ACT "
              f"top-1 {r['z_top1']} (group {r['z_group_size']}, chance {r['z_chance']:.3f})", flush=True)
    payload = {"benchmark": "act_reliability", "commit": git_commit(), "machine": machine_info(args.threads),
               "data": args.data, **runs}
    RESULTS.mkdir(parents=True, exist_ok=True)
    text = json.dumps(payload, indent=1)
    (RESULTS / f"{args.name}.json").write_text(text)
    if args.json:
        Path(args.json).write_text(text)
    from lcb_ros.evaluation.chat_report import chat_markdown

    cmd = "python benchmarks/act_reliability.py " + " ".join(sys.argv[1:] if argv is None else argv)
    (RESULTS / f"{args.name}.md").write_text(
        f"# {args.name}\n\ncommit `{payload['commit']}` · `{cmd}`\n\n" + chat_markdown([RESULTS / f"{args.name}.json"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
