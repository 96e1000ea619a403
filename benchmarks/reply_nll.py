"""Where in its reply does a planner disagree with the training data? Teacher-forced, token by token.

    python benchmarks/reply_nll.py --data DIR --checkpoint PLANNER [PLANNER ...] [--frames 24] [--seed 0] [--name reply_nll]

The LM term of `lcb train lcb` is the mean negative log-likelihood over every reply token of a
batch. A reply form the planner has not learnt to start can hide in that mean: once its first
words are given, the rest of a long checked sort reply is nearly copied from the prompt, so the
mean falls while greedy decoding still opens with the old form and never reaches the new one.
This builds `--frames` training conversations (seeded; full mode, as `lcb train lcb` builds them
for the planner's own config) from a demonstration directory, and for each planner reports, by
reply form, each row run through the training forward: the mean token NLL (what the LM term
sees), the NLL of the first reply token, the largest token NLL of a reply (median over replies),
the share of replies whose every token is the greedy choice (teacher-forced exactness), and the
most common greedy first token against the wanted one. Every planner reads the same
conversations and frames. Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import random
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402


def conversations(directory: str, planner_config, frames: int, seed: int, reasoning_hops: int) -> list[dict]:
    """`frames` (episode frame, training conversation) pairs whose reply acts, full mode."""
    from lcb_ros.chat_data import ChatDataConfig, episode_step_sample
    from lcb_ros.planner.tokens import ACT_TOKEN
    from sim_bridge.dataset import EpisodeDataset

    ds = EpisodeDataset(directory)
    if len(ds) == 0:
        raise SystemExit(f"no episodes in {directory!r} (give the directory `lcb data generate --out` wrote)")
    cfg = ChatDataConfig(short_prob=0.0, explain_first_prob=0.0, reasoning_hops=reasoning_hops,
                         first_hop_form=planner_config.scene_text_form, partner_form=planner_config.partner_form,
                         sort_checks=planner_config.sort_checks,
                         sort_check_form=planner_config.sort_check_form)
    rng = random.Random(seed)
    rows, tries = [], 0
    while len(rows) < frames and tries < 50 * frames:
        tries += 1
        ep = ds[rng.randrange(len(ds))]
        t = rng.randrange(len(ep.low_level_instructions))
        sample = episode_step_sample(ep, t, rng, cfg)
        if ACT_TOKEN in sample.conversation[-1]["content"]:
            rows.append({"rgb": ep.rgb[t], "conversation": sample.conversation, "form": sample.form,
                         "episode_seed": int(ep.seed), "t": t})
    return rows


def reply_scores(model, rgb, conversation) -> dict | None:
    """Teacher-forced NLL of each wanted reply token (with its end-of-turn token), tokenised and run
    exactly as `lcb train lcb` runs a row (`training_example`, `LCBPlanner.forward`), and the greedy
    token at each position. None if the conversation exceeds the planner's max_prompt_tokens
    (training drops such rows too)."""
    import torch

    from lcb_ros.planner.inference import image_to_tensor
    from lcb_ros.planner.prompting import IGNORE, PromptTooLong, training_example

    cfg = model.config
    pixels = image_to_tensor(rgb, cfg.image_width, cfg.image_height)                  # (1, 3, H, W)
    try:
        ex = training_example(model.tokenizer, cfg.system_prompt("full"), conversation,
                              model.image_texts(pixels)[0], cfg.max_prompt_tokens)
    except PromptTooLong:
        return None
    ids, labels = torch.tensor([ex.input_ids]), torch.tensor(ex.labels)                 # (1, T), (T,)
    with torch.inference_mode():
        logits = model(ids, torch.ones_like(ids), pixels)["logits"][0, :-1].float()     # (T-1, V)
    reply = labels[1:] != IGNORE                                                        # (T-1,)
    logp = torch.log_softmax(logits[reply], -1)                                         # (R, V)
    wanted = labels[1:][reply]                                                          # (R,)
    nll = -logp[torch.arange(len(wanted)), wanted]                                      # (R,)
    greedy = logp.argmax(-1)                                                            # (R,)
    tok = model.tokenizer
    return {"nll": nll.tolist(), "exact": bool((greedy == wanted).all()),
            "first_wanted": tok.decode(wanted[:1].tolist()), "first_greedy": tok.decode(greedy[:1].tolist())}


def summarise(scores: list[dict]) -> dict:
    first = Counter((s["first_wanted"], s["first_greedy"]) for s in scores).most_common(1)[0][0]
    return {"replies": len(scores), "mean_nll": float(np.mean([np.mean(s["nll"]) for s in scores])),
            "first_nll_median": float(np.median([s["nll"][0] for s in scores])),
            "max_nll_median": float(np.median([max(s["nll"]) for s in scores])),
            "exact": float(np.mean([s["exact"] for s in scores])),
            "first_token": {"wanted": first[0], "greedy": first[1]}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a demonstration directory (lcb data generate --out)")
    p.add_argument("--checkpoint", nargs="+", required=True, help="planner directories; the first one's config "
                   "(sort_checks, scene_text_form, partner_form) builds the conversations")
    p.add_argument("--frames", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reasoning-hops", type=int, default=2, help="as `lcb train lcb --reasoning-hops`")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--name", default="reply_nll")
    args = p.parse_args(argv)
    if args.frames < 1:
        raise SystemExit(f"--frames must be >= 1, got {args.frames}")
    import torch

    from lcb_ros.planner.modeling_planner import LCBPlanner

    torch.set_num_threads(args.threads)
    planners = [LCBPlanner.from_pretrained(c).eval() for c in args.checkpoint]
    rows = conversations(args.data, planners[0].config, args.frames, args.seed, args.reasoning_hops)
    if not rows:
        raise SystemExit(f"no acting full-mode replies could be built from {args.data!r}")
    results = []
    for ck, planner in zip(args.checkpoint, planners):
        scores = [s | {"form": r["form"]} for r in rows
                  if (s := reply_scores(planner, r["rgb"], r["conversation"])) is not None]
        if len(scores) < len(rows):
            print(f"{ck}: {len(rows) - len(scores)} of {len(rows)} conversations exceed its max_prompt_tokens; "
                  "not scored", flush=True)
        for form in sorted({s["form"] for s in scores}):
            results.append({"checkpoint": ck, "form": form, **summarise([s for s in scores if s["form"] == form])})
    command = (f"python benchmarks/reply_nll.py --data {args.data} --checkpoint {' '.join(args.checkpoint)} "
               f"--frames {args.frames} --seed {args.seed} --reasoning-hops {args.reasoning_hops} --name {args.name}")
    lines = [f"`{command}`; the same {len(rows)} full-mode training conversations for every planner.", "",
             "| planner | reply form | replies | mean token NLL | first-token NLL (median) | largest token NLL (median) "
             "| every token greedy-right | first token: wanted → greedy (most common) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        ft = r["first_token"]
        lines.append(f"| {r['checkpoint']} | {r['form']} | {r['replies']} | {r['mean_nll']:.2f} | "
                     f"{r['first_nll_median']:.2f} | {r['max_nll_median']:.2f} | {r['exact']:.2f} | "
                     f"`{ft['wanted']}` → `{ft['greedy']}` |")
    md = "\n".join(lines)
    print(md)
    samples = [{k: r[k] for k in ("episode_seed", "t", "form")} | {"reply": r["conversation"][-1]["content"]}
               for r in rows]
    save(args.name, {"command": command, "config": vars(args), "results": results, "samples": samples}, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
