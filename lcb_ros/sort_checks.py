"""Sort replies that check the board before they name the step (PlannerConfig.sort_checks).

A sort re-plan has one hard decision: which colour group is the first, in the request's order,
with a block not yet in its corner. Asked for the step alone, a planner must make it in the few
tokens of the block's name; trained so, none has named the current step (docs/results.md, "Sort").
A checked reply walks the groups the way the task does and says, block by block, what the scene
text's "In corners:" clause says, so each word it writes is a lookup or a copy from a few tokens
before it:

    "Blue blocks to the top left corner: blue cube in, blue moon in. Green blocks to the top right
    corner: green cube in, green star not in. So I will push the green star to the top right corner <ACT>."

With sort_check_form "copy" each check is instead the block's clause of the by_block scene text
verbatim ("green cube: top right corner, green star: no corner"): a copy from after the block's
name in the prompt, so the one decision left is to stop at the first block whose corner is not its
group's. In R22-R23 that decision failed most often (docs/results.md, "Sort"), so sort_check_form
"copy_left" also states it, group by group, a few tokens after the checks it reads ("Left: green
star." / "Left: none."), and the step copies the first name of the last such sentence.

Those forms stop at the first group with a block left, so every group before it reads "in": in
training most copied clauses are the group's own corner, and R24's wrong checks mostly wrote it
(a block in another corner or none said to be in the header's). sort_check_form "copy_left_all"
checks every group, so a clause is as often "no corner" as the board has unplaced blocks, and the
step names the first block of the first "Left:" that is not "none". R25 read the board better so
(docs/results.md, "Sort") but seldom named that first one, a choice among up to four sentences;
"copy_all" keeps every group's checks and copy_left's "Left:" sentences, which stop at the first
group with a block left, so the step again copies the last "Left:".

Inside a group the expert's order is by distance at reset, which the text does not show; a frame
whose step is a group's second unplaced block lists that block first under "Left:", so the text
and the step agree (either unplaced block of the group is progress).

The reply is built from the demonstration's goal (the colour order and each colour's corner) and
its block positions at the frame, with the sort task's own rule for "in its corner", so it agrees
with the step the expert was executing; a frame where it would not (a block knocked out of a
finished corner, the step already done) gets None and the plain answer.
"""
from __future__ import annotations

import re

from lcb_ros.planner.configuration_planner import SORT_CHECK_FORMS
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


def region_of(xy) -> str:
    """The sort region a table xy lies in ("top left corner", ...), or "no corner" (the by_block
    scene text's word for a block; the sort task's rule)."""
    from sim_bridge.constants import CORNERS

    return next((c for c in CORNERS if in_corner(xy, c)), "no corner")


def checked_sort_reply(goal: dict, blocks: dict, step: str, form: str = "verdict") -> str | None:
    """The checked reply for the frame whose current sub-goal is `step` ("push the green star to
    the top right corner"), with `blocks` = {name: table xy} in the order the scene text lists
    them; None when the board and the step disagree (see the module docstring). form: how each
    block is checked, "verdict" ("red moon in" / "red moon not in"), "copy" (its by_block scene
    clause, "red moon: top left corner" / "red moon: no corner"), "copy_left" (the copy with a
    "Left: ..." sentence after each group), "copy_left_all" (copy_left for every group, not only
    up to the first one with a block left), or "copy_all" (every group's copy, with copy_left's
    "Left:" sentences: up to the first group with a block left)."""
    if form not in SORT_CHECK_FORMS:
        raise ValueError(f"form must be one of {SORT_CHECK_FORMS}, got {form!r}")
    sentences, step, found = [], step.strip().rstrip("."), None   # found: the step is the first unfinished group's
    for colour, corner in colour_groups(goal):
        group = [name for name in blocks if name.split()[0] == colour]
        placed = {name: in_corner(blocks[name], corner) for name in group}
        if form != "verdict":
            checks = ", ".join(f"{name}: {region_of(blocks[name])}" for name in group)
        else:
            checks = ", ".join(f"{name} {'in' if placed[name] else 'not in'}" for name in group)
        sentences.append(f"{colour[0].upper()}{colour[1:]} blocks to the {corner}: {checks}.")
        left = [name for name in group if not placed[name]]
        is_step = {name: step == f"push the {name} to the {corner}" for name in left}
        if form in ("copy_left", "copy_left_all") or (form == "copy_all" and found is None):
            if found is None:
                left.sort(key=lambda name: not is_step[name])           # the step's block first; stable
            sentences.append(f"Left: {', '.join(left) if left else 'none'}.")
        if left and found is None:
            found = any(is_step.values())
            if form not in ("copy_left_all", "copy_all"):
                break
    if not found:
        return None   # every group is done (a stop, not a step), or the board disagrees with the step
    return f"{' '.join(sentences)} So I will {step} {ACT_TOKEN}."


CHECK_GROUP = re.compile(r"(\w+) blocks to the ((?:top|bottom) (?:left|right) corner): ([^.]*)\.")
LEFT = re.compile(r"Left: ([^.]*)\.")
CHECK_BLOCK = re.compile(r"(\w+ \w+)(?: (not in|in)|: (no corner|(?:top|bottom) (?:left|right) corner))")


def read_checks(reply: str) -> list[tuple[str, str, list[tuple[str, bool]]]]:
    """The checks a reply states, in its order: [(colour, corner, [(block, said in?)])], the inverse
    of checked_sort_reply's sentences in either form (a copied corner says "in" when it is the
    group's) (benchmarks/sort_plans.py scores a planner's checks with it).
    Text that is not a check sentence is skipped, so a malformed reply reads as fewer checks."""
    groups = []
    for colour, corner, checks in CHECK_GROUP.findall(reply):
        said = [CHECK_BLOCK.fullmatch(c.strip()) for c in checks.split(",")]
        groups.append((colour.lower(), corner, [(m.group(1), m.group(2) == "in" if m.group(2) else m.group(3) == corner)
                                                for m in said if m]))
    return groups


def read_left(reply: str) -> list[list[str]]:
    """The blocks each "Left: ..." sentence of a copy_left reply names, in its order ([] for
    "Left: none."); no sentences for the other forms."""
    return [[] if names.strip() == "none" else [n.strip() for n in names.split(",")]
            for names in LEFT.findall(reply)]
