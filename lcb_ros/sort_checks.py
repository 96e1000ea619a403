"""Sort replies that check the board before they name the step (PlannerConfig.sort_checks).

A sort re-plan has one hard decision: which colour group is the first, in the request's order,
with a block not yet in its corner. Asked for the step alone, a planner must make it in the few
tokens of the block's name; trained so, none has named the current step (docs/results.md, "Sort").
A checked reply walks the groups the way the task does and says, block by block, what the scene
text's "In corners:" clause says, so each word it writes is a lookup or a copy from a few tokens
before it:

    "Blue blocks to the top left corner: blue cube in, blue moon in. Green blocks to the top right
    corner: green cube in, green star not in. So I will push the green star to the top right corner <ACT>."

The reply is built from the demonstration's goal (the colour order and each colour's corner) and
its block positions at the frame, with the sort task's own rule for "in its corner", so it agrees
with the step the expert was executing; a frame where it would not (a block knocked out of a
finished corner, the step already done) gets None and the plain answer.
"""
from __future__ import annotations

import re

from lcb_ros.planner.tokens import ACT_TOKEN


def colour_groups(goal: dict) -> list[tuple[str, str]]:
    """[(colour, corner)] in the order the task sorts them: the request's colour order (the sort
    task's goal "order" lists blocks grouped so), with each colour's assigned corner."""
    order, assignment = goal.get("order"), goal.get("assignment")
    if not order or not assignment:
        raise ValueError(f"a sort goal needs 'order' and 'assignment', got {sorted(goal)}")
    colours = list(dict.fromkeys(name.split()[0] for name in order))
    missing = [c for c in colours if c not in assignment]
    if missing:
        raise ValueError(f"the sort goal assigns no corner to {missing} (assignment {assignment})")
    return [(c, assignment[c]) for c in colours]


def in_corner(xy, corner: str) -> bool:
    """The sort task's rule (sim_bridge.tasks.higher.Sort.block_in_corner) on a table xy."""
    import numpy as np

    from sim_bridge.constants import SORT_SUCCESS
    from sim_bridge.tasks.higher import corner_center

    return bool(np.linalg.norm(np.asarray(xy, float) - corner_center(corner)) < SORT_SUCCESS)


def checked_sort_reply(goal: dict, blocks: dict, step: str) -> str | None:
    """The checked reply for the frame whose current sub-goal is `step` ("push the green star to
    the top right corner"), with `blocks` = {name: table xy} in the order the scene text lists
    them; None when the board and the step disagree (see the module docstring)."""
    sentences = []
    for colour, corner in colour_groups(goal):
        group = [name for name in blocks if name.split()[0] == colour]
        placed = {name: in_corner(blocks[name], corner) for name in group}
        checks = ", ".join(f"{name} {'in' if placed[name] else 'not in'}" for name in group)
        sentences.append(f"{colour[0].upper()}{colour[1:]} blocks to the {corner}: {checks}.")
        if not all(placed.values()):
            todo = [f"push the {name} to the {corner}" for name in group if not placed[name]]
            if step.strip().rstrip(".") not in todo:
                return None
            return f"{' '.join(sentences)} So I will {step.strip().rstrip('.')} {ACT_TOKEN}."
    return None   # every group is done: the frame is a stop, not a step


CHECK_GROUP = re.compile(r"(\w+) blocks to the ((?:top|bottom) (?:left|right) corner): ([^.]*)\.")
CHECK_BLOCK = re.compile(r"(\w+ \w+) (not in|in)")


def read_checks(reply: str) -> list[tuple[str, str, list[tuple[str, bool]]]]:
    """The checks a reply states, in its order: [(colour, corner, [(block, said in?)])], the inverse
    of checked_sort_reply's sentences (benchmarks/sort_plans.py scores a planner's checks with it).
    Text that is not a check sentence is skipped, so a malformed reply reads as fewer checks."""
    groups = []
    for colour, corner, checks in CHECK_GROUP.findall(reply):
        said = [CHECK_BLOCK.fullmatch(c.strip()) for c in checks.split(",")]
        groups.append((colour.lower(), corner, [(m.group(1), m.group(2) == "in") for m in said if m]))
    return groups
