"""Which way a checked sort reply's copied clauses go wrong, from a sort_plans.py result file.

    python benchmarks/sort_copies.py benchmarks/results/sort_plans_r24_full.json [--name NAME]

A copy-form check ("red moon: top left corner", sort_check_form "copy" / "copy_left" /
"copy_left_all" / "copy_all") should be the block's clause of the scene text's "Corner of each block:". The
result file keeps each re-plan's reply and its episode seed, but not the board, so this replays the
same episodes with the scripted expert (the boards sort_plans.py asked about; deterministic) and
compares each copied clause with the block's true sort region (the task's rule). A wrong clause
is one of: the group's own corner (the header's: "Red blocks to the top left corner: red moon: top
left corner" for a block that is not there), "no corner" for a block in a corner, or another
corner. It also counts, from the replies alone, those whose step is the first name of their first
"Left:" sentence with one (copy_left forms), and how the wrong steps go wrong (step_errors).
Writes benchmarks/results/NAME.{json,md} (default: the input's name + "_copies").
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
from sort_plans import first_left, left_step  # noqa: E402

KINDS = ("right", "wrote_group_corner", "wrote_no_corner", "wrote_other_corner")
STEP_ERRORS = ("wrong", "repeats_previous", "verdict_lists_current", "verdict_block_other_corner")


def clause_kinds(reply: str, blocks_xy: dict) -> dict:
    """Counts of KINDS over the reply's copied clauses, group by group."""
    from lcb_ros.sort_checks import CHECK_BLOCK, CHECK_GROUP, region_of

    n = dict.fromkeys(KINDS, 0)
    for _, corner, checks in CHECK_GROUP.findall(reply):
        for check in checks.split(","):
            m = CHECK_BLOCK.fullmatch(check.strip())
            if m is None or m.group(3) is None or m.group(1) not in blocks_xy:
                continue                                             # not a copied clause
            block, said = m.group(1), m.group(3)
            true = region_of(blocks_xy[block])
            kind = ("right" if said == true else "wrote_group_corner" if said == corner
                    else "wrote_no_corner" if said == "no corner" else "wrote_other_corner")
            n[kind] += 1
    return n


def step_errors(plans: list[dict]) -> dict:
    """How one episode's wrong steps go wrong, from its replies and the simulator's sub-goal: the
    step repeats the previous re-plan's step; the reply's own verdict (the blocks of its first
    "Left:" with one) lists the current block; the step names one of those blocks but not its
    group's corner."""
    from lcb_ros.chat_data import step_from_reply

    n = dict.fromkeys(STEP_ERRORS, 0)
    previous = None
    for p in plans:
        stated, truth = step_from_reply(p["reply"]), p["truth"].strip().rstrip(".")
        if stated is not None and stated != truth:
            n["wrong"] += 1
            n["repeats_previous"] += stated == previous
            verdict = first_left(p["reply"])
            if verdict is not None:
                corner, names = verdict
                n["verdict_lists_current"] += any(truth.startswith(f"push the {b} ") for b in names)
                n["verdict_block_other_corner"] += any(stated.startswith(f"push the {b} ") for b in names) and \
                    not stated.endswith(f" {corner}")
        previous = stated
    return n


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results", help="a benchmarks/sort_plans.py JSON (full mode, a copy form)")
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    path = Path(args.results)
    data = json.loads(path.read_text())
    if data.get("benchmark") is None or "episodes" not in data:
        raise SystemExit(f"{path} is not a sort_plans.py result (no 'episodes')")
    unnamed = re.search(r"--sort-unnamed (\w+)", data.get("command", ""))
    from lcb_ros.chat_data import step_from_reply
    from sim_bridge.experts import make_expert
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=8, sort_unnamed=unnamed.group(1) if unnamed else "cheapest"))
    totals, errors = dict.fromkeys(KINDS, 0), dict.fromkeys(STEP_ERRORS, 0)
    try:
        for ep in data["episodes"]:
            for k, v in step_errors(ep["plans"]).items():
                errors[k] += v
            plans = {p["step"]: p for p in ep["plans"]}
            env.reset(seed=ep["seed"], family="sort")
            if env.task_info.instruction != ep["instruction"]:
                raise SystemExit(f"seed {ep['seed']} replays {env.task_info.instruction!r}, the file has "
                                 f"{ep['instruction']!r}: not the file's episodes")
            expert = make_expert("sort")
            expert.reset(env)
            for t in range(max(plans) + 1):
                if t in plans:
                    xy = {b: p[:2] for b, p in env.block_positions().items()}
                    for k, v in clause_kinds(plans[t]["reply"], xy).items():
                        totals[k] += v
                _, _, done, info = env.step(expert.act(env))
                if done or info.get("success"):
                    break
    finally:
        env.close()
    wrong = sum(totals[k] for k in KINDS[1:])
    replies = [p["reply"] for ep in data["episodes"] for p in ep["plans"]]
    with_left = [r for r in replies if left_step(r)]
    copies_left = sum(step_from_reply(r) == left_step(r) for r in with_left)
    name = args.name or f"{path.stem}_copies"
    payload = {"source": str(path), "source_commit": data.get("commit"), "counts": totals, "wrong": wrong,
               "replies": len(replies), "replies_with_left": len(with_left), "step_is_first_left": copies_left,
               "step_errors": errors}
    md = (f"From `{path.name}` (commit `{data.get('commit')}`): `python benchmarks/sort_copies.py {path}`\n\n"
          "| copied clauses | right | wrong | wrote the group's own corner | wrote \"no corner\" | wrote another corner |\n"
          "|---|---|---|---|---|---|\n"
          f"| {sum(totals.values())} | {totals['right']} | {wrong} | {totals['wrote_group_corner']} "
          f"| {totals['wrote_no_corner']} | {totals['wrote_other_corner']} |\n\n"
          f"Of {len(replies)} replies, {len(with_left)} have a \"Left:\" sentence that names a block; in "
          f"{copies_left} of them the step is the first name of the first such sentence.\n\n"
          "| wrong steps | repeat the previous re-plan's step | the reply's verdict lists the current block "
          "| name a block of the verdict, not its group's corner |\n|---|---|---|---|\n"
          f"| {errors['wrong']} | {errors['repeats_previous']} | {errors['verdict_lists_current']} "
          f"| {errors['verdict_block_other_corner']} |\n")
    save(name, payload, md)
    print(md)
    return payload


if __name__ == "__main__":
    main()
