"""Which hop of the reasoning task does a planner's reply get wrong?

    python benchmarks/reasoning_hops.py RESULTS.json [--method lcb] [--name reasoning_hops]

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


def load_scene_text(planner_dir: str):
    """rgb frame -> the scene text the planner at planner_dir writes into its prompt for it."""
    import torch

    from lcb_ros.planner import Planner
    from lcb_ros.planner.inference import image_to_tensor

    planner = Planner.from_pretrained(planner_dir)
    if not planner.config.scene_text:
        raise SystemExit(f"--planner {planner_dir!r} has scene_text off: its prompt has no scene text to check")
    w, h = planner.config.image_width, planner.config.image_height

    @torch.inference_mode()
    def scene_text(rgb):
        return planner.model.image_texts(image_to_tensor(rgb, w, h))[0]
    return scene_text


def main(argv=None) -> int:
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", help="lcb eval --json file with reasoning episodes")
    ap.add_argument("--method", default="lcb")
    ap.add_argument("--name", default="reasoning_hops")
    ap.add_argument("--planner", default=None,
                    help="planner directory with scene_text: also check its scene text on each first frame")
    args = ap.parse_args(argv)

    results = json.loads(Path(args.results).read_text())
    episodes = [e for e in results.get("episodes", {}).get(args.method, []) if e["family"] == "reasoning"]
    if not episodes:
        raise SystemExit(f"no reasoning episodes of method {args.method!r} in {args.results!r}")
    if results.get("config", {}).get("planner_mode") != "full":
        print("note: the replies state the step only in --planner-mode full; short replies count as wrong")
    scene_text = load_scene_text(args.planner) if args.planner else None
    env = PushingEnv(PushingEnvConfig(render=scene_text is not None,
                                      num_blocks=results.get("config", {}).get("num_blocks", 8)))
    rows = []
    for e in episodes:
        obs = env.reset(seed=e["seed"], family="reasoning")
        goal = env.task_info.goal
        block, target = stated_step(e["planner_texts"][0] if e["planner_texts"] else "")
        hop1 = block == goal["block"]
        rows.append({"seed": e["seed"], "attribute": goal["attribute"], "hop1": hop1,
                     "both": hop1 and target == goal["target_block"], "success": bool(e["success"]),
                     "stated": [block, target], "task": [goal["block"], goal["target_block"]]})
        if scene_text is not None:
            m = re.search(rf"the ([a-z]+ [a-z]+) is closest to the {goal['corner']}", scene_text(obs.rgb))
            rows[-1]["scene_block"] = m.group(1) if m else None
    n = len(rows)
    share = {k: sum(r[k] for r in rows) / n for k in ("hop1", "both", "success")}
    wrong_but_solved = sum(r["success"] and not r["both"] for r in rows)
    by_attribute = {a: {"episodes": sum(r["attribute"] == a for r in rows),
                        "both": sum(r["both"] for r in rows if r["attribute"] == a)} for a in ("color", "shape")}
    md = (f"`python benchmarks/reasoning_hops.py {args.results} --method {args.method}`; "
          f"{n} reasoning episodes (checkpoint `{results.get('checkpoint', '?')}`).\n\n"
          "| measure | share |\n|---|---|\n"
          f"| first reply pushes the block closest to the corner (hop 1) | {share['hop1']:.2f} |\n"
          f"| ... and names its colour / shape partner as the target (both hops) | {share['both']:.2f} |\n"
          f"| success | {share['success']:.2f} |\n"
          f"| success although the stated step was wrong | {wrong_but_solved / n:.2f} |\n\n"
          + "Both hops right by attribute: " + ", ".join(f"{a} {v['both']} of {v['episodes']}"
                                                        for a, v in by_attribute.items()) + ".\n")
    if scene_text is not None:
        right = [r for r in rows if r["scene_block"] == r["task"][0]]
        wrong = [r for r in rows if r["scene_block"] != r["task"][0]]
        share["scene_names_hop1"] = len(right) / n
        md += (f"\nThe scene text (`--planner {args.planner}`) names the block closest to the task's corner in "
               f"{len(right)} of {n} first frames. Hop 1 right when it does: {sum(r['hop1'] for r in right)} of "
               f"{len(right)}; when it does not: {sum(r['hop1'] for r in wrong)} of {len(wrong)}.\n")
    print(md)
    save(args.name, {"results": args.results, "method": args.method, "episodes": n, **share,
                     "success_with_wrong_step": wrong_but_solved / n, "by_attribute": by_attribute, "rows": rows}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
