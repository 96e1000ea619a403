"""Which hop of the reasoning task does a planner's reply get wrong?

    python benchmarks/reasoning_hops.py RESULTS.json [--method lcb] [--planner DIR] [--name reasoning_hops]
    python benchmarks/reasoning_hops.py --planner DIR --first-replies 20 [--seed 3] [--name ...]

RESULTS.json is an `lcb eval --families reasoning --planner-mode full --json` file. For each of its
reasoning episodes the simulator is reset with the episode's seed (no rendering) to read the task's
goal, and the planner's first reply ("The red moon is closest to the top left corner, so I will
push the red moon to the red pentagon <ACT>.") is parsed for the step it states:
- hop 1: the pushed block is the block closest to the corner;
- hop 2: the target is the other block of the asked colour or shape, given hop 1;
- success, and success with a wrong stated step (z_ACT read at `<ACT>` can still move the policy
  to the right place).
With `--planner DIR` (a planner with scene_text), each episode's first frame is rendered and the
planner's scene text for it is read: does it name the closest block for the task's corner? That
splits hop-1 errors into perception (the detector's text is wrong) and reading (the text is right,
the reply is not).
With `--first-replies N` and no results file, the planner at DIR writes the first reply itself on
the first frames of the first N reasoning episodes of `lcb eval --seed S` (no episode is run, so
there is no success column): the hops of a checkpoint in half a minute, during training.
Saves JSON + a markdown table under benchmarks/results/.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402

def stated_step(reply: str) -> tuple[str | None, str | None]:
    """(block, target) of the step a reply states (read as a re-plan reads it), or (None, None)."""
    from lcb_ros.chat_data import step_from_reply

    m = re.fullmatch(r"push the (.+?) to the (.+)", step_from_reply(reply) or "")
    return m.groups() if m else (None, None)


def load_planner(planner_dir: str, overrides: dict):
    from lcb_ros.planner import Planner

    planner = Planner.from_pretrained(planner_dir, **overrides)
    if not planner.config.scene_text:
        raise SystemExit(f"--planner {planner_dir!r} has scene_text off: its prompt has no scene text to check")
    return planner


def scene_block(planner, rgb, corner: str) -> str | None:
    """The block the planner's scene text for this frame names as closest to `corner`."""
    import torch

    from lcb_ros.chat_data import block_named_closest
    from lcb_ros.planner.inference import image_to_tensor

    with torch.inference_mode():
        text = planner.model.image_texts(image_to_tensor(rgb, planner.config.image_width,
                                                         planner.config.image_height))[0]
    return block_named_closest(text, corner, planner.config.scene_text_form)


def main(argv=None) -> int:
    from lcb_ros.chat_data import request_message
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", nargs="?", help="lcb eval --json file with reasoning episodes")
    ap.add_argument("--method", default="lcb")
    ap.add_argument("--name", default="reasoning_hops")
    ap.add_argument("--planner", default=None,
                    help="planner directory with scene_text: also check its scene text on each first frame")
    ap.add_argument("--first-replies", type=int, default=0,
                    help="without RESULTS.json: let --planner write the first reply of this many episodes")
    ap.add_argument("--seed", type=int, default=3, help="with --first-replies: lcb eval's base seed")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (1 beside a training run)")
    ap.add_argument("--planner-set", default="{}",
                    help='with --first-replies: PlannerConfig fields to change at load, as JSON (e.g. '
                         '\'{"block_pairs": false}\': does the reply use what that option writes?)')
    args = ap.parse_args(argv)
    if (args.results is None) == (args.first_replies <= 0) or (args.first_replies > 0 and not args.planner):
        raise SystemExit("give RESULTS.json, or --planner DIR with --first-replies N > 0 (not both)")

    import torch

    torch.set_num_threads(args.threads)
    overrides = json.loads(args.planner_set)
    if overrides and not args.first_replies:
        raise SystemExit("--planner-set changes the prompt, so it needs --first-replies (an eval file's replies "
                         "were written with the saved config)")
    planner = load_planner(args.planner, overrides) if args.planner else None
    if args.results:
        results = json.loads(Path(args.results).read_text())
        episodes = [e for e in results.get("episodes", {}).get(args.method, []) if e["family"] == "reasoning"]
        if not episodes:
            raise SystemExit(f"no reasoning episodes of method {args.method!r} in {args.results!r}")
        if results.get("config", {}).get("planner_mode") != "full":
            print("note: the replies state the step only in --planner-mode full; short replies count as wrong")
        command = f"{args.results} --method {args.method}" + (f" --planner {args.planner}" if planner else "")
        source = f"checkpoint `{results.get('checkpoint', '?')}`"
    else:   # the reply is written below, on the frame the loop resets to
        from lcb_ros.evaluation.loop import EvalConfig

        cfg = EvalConfig(families=("reasoning",), episodes=args.first_replies, seed=args.seed)
        episodes = [{"seed": cfg.seed_for("reasoning", i), "planner_texts": None, "success": None}
                    for i in range(args.first_replies)]
        command = f"--planner {args.planner} --first-replies {args.first_replies} --seed {args.seed}" + \
            (f" --planner-set '{args.planner_set}'" if overrides else "")
        source = "first replies only, no episode run"
    env = PushingEnv(PushingEnvConfig(render=planner is not None, num_blocks=8))
    rows = []
    try:
        for e in episodes:
            obs = env.reset(seed=e["seed"], family="reasoning")
            goal = env.task_info.goal
            if e["planner_texts"] is None:
                request = request_message("reasoning", env.task_info.instruction)
                e["planner_texts"] = [planner.plan(obs.rgb, [{"role": "user", "content": request}], mode="full").text]
            block, target = stated_step(e["planner_texts"][0] if e["planner_texts"] else "")
            hop1 = block == goal["block"]
            rows.append({"seed": e["seed"], "attribute": goal["attribute"], "hop1": hop1,
                         "both": hop1 and target == goal["target_block"], "success": e["success"],
                         "stated": [block, target], "task": [goal["block"], goal["target_block"]],
                         "reply": e["planner_texts"][0] if e["planner_texts"] else ""})
            if planner is not None:
                rows[-1]["scene_block"] = scene_block(planner, obs.rgb, goal["corner"])
    finally:
        env.close()
    n = len(rows)
    share = {k: sum(r[k] for r in rows) / n for k in ("hop1", "both")}
    by_attribute = {a: {"episodes": sum(r["attribute"] == a for r in rows),
                        "both": sum(r["both"] for r in rows if r["attribute"] == a)} for a in ("color", "shape")}
    md = (f"`python benchmarks/reasoning_hops.py {command}`; {n} reasoning episodes ({source}).\n\n"
          "| measure | share |\n|---|---|\n"
          f"| first reply pushes the block closest to the corner (hop 1) | {share['hop1']:.2f} |\n"
          f"| ... and names its colour / shape partner as the target (both hops) | {share['both']:.2f} |\n")
    if args.results:
        share["success"] = sum(bool(r["success"]) for r in rows) / n
        share["success_with_wrong_step"] = sum(bool(r["success"]) and not r["both"] for r in rows) / n
        md += (f"| success | {share['success']:.2f} |\n"
               f"| success although the stated step was wrong | {share['success_with_wrong_step']:.2f} |\n")
    md += "\nBoth hops right by attribute: " + ", ".join(f"{a} {v['both']} of {v['episodes']}"
                                                     for a, v in by_attribute.items()) + ".\n"
    if planner is not None:
        right = [r for r in rows if r["scene_block"] == r["task"][0]]
        wrong = [r for r in rows if r["scene_block"] != r["task"][0]]
        share["scene_names_hop1"] = len(right) / n
        md += (f"\nThe scene text names the block closest to the task's corner in {len(right)} of {n} first "
               f"frames. Hop 1 right when it does: {sum(r['hop1'] for r in right)} of {len(right)}; when it "
               f"does not: {sum(r['hop1'] for r in wrong)} of {len(wrong)}.\n")
    print(md)
    save(args.name, {"results": args.results, "planner": args.planner, "planner_set": overrides,
                     "method": args.method, "episodes": n,
                     **share, "by_attribute": by_attribute, "rows": rows}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
