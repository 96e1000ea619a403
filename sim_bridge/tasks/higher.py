"""Higher-level tasks (PaLM-E's Language-Table experiments): reasoning and long-horizon sort.

Reasoning: "There is a block that is closest to the {corner}. Push that block to the other block
of the same {color/shape}." Success: the two blocks closer than 0.05 (block-to-block rule).

Sort: "sort the blocks by color into corners" (all four colours, any colour-to-corner
assignment with distinct corners counts) or "put the {c0} blocks in the {L0}, ..." (the named
colours, the named corners). A block is in its corner when within SORT_SUCCESS of the corner
region centre (board corner moved SORT_CORNER_INSET inwards on both axes). Success = every block
of every assigned colour in its corner; step budget = SORT_STEPS_PER_BLOCK x assigned blocks.
Sub-goals are one "push the {block} to the {corner}" per assigned block, in a fixed order chosen
at reset; the current sub-goal is the first one not yet satisfied.
"""
from __future__ import annotations

import itertools

import numpy as np

from sim_bridge import constants as C
from sim_bridge.env_types import SceneState, TaskInfo
from sim_bridge.tasks.base import BoardRejected, Task, dist, reachable

ATTRIBUTES = ("color", "shape")
SORT_CORNER_NAMES = tuple(C.CORNERS)  # "top left corner", ...


def corner_center(corner: str) -> np.ndarray:
    cx, cy = C.CORNERS[corner]
    bx, by = C.BOARD_CENTER
    return np.array([cx + np.sign(bx - cx) * C.SORT_CORNER_INSET, cy + np.sign(by - cy) * C.SORT_CORNER_INSET])


class Reasoning(Task):
    family = "reasoning"

    def _reset(self, state: SceneState) -> TaskInfo:
        if self.num_blocks < 8:
            raise ValueError(f"reasoning needs the 8-block set (pairs per colour and shape), got {self.num_blocks}")
        corner = self.choice(SORT_CORNER_NAMES)
        attribute = self.choice(ATTRIBUTES)
        ranked = sorted(state.blocks, key=lambda n: dist(state.xy(n), C.CORNERS[corner]))
        d0, d1 = (dist(state.xy(n), C.CORNERS[corner]) for n in ranked[:2])
        if d1 - d0 < C.REASONING_CLOSEST_MARGIN:
            raise BoardRejected("closest block to the corner is ambiguous")
        a = ranked[0]
        part = 0 if attribute == "color" else 1
        partners = [n for n in state.blocks if n != a and n.split()[part] == a.split()[part]]
        self.block, self.other = a, partners[0]
        text = (f"There is a block that is closest to the {corner}. "
                f"Push that block to the other block of the same {attribute}.")
        sub = f"push the {a} to the {self.other}"
        return self.make_info(text, {"block": a, "target_block": self.other, "corner": corner,
                                     "attribute": attribute}, [sub])

    def success(self, state):
        return dist(state.xy(self.block), state.xy(self.other)) < C.BLOCK_TO_BLOCK_SUCCESS

    def target_xy(self, state):
        return state.xy(self.other)


class Sort(Task):
    """Sort by colour into corners. A request that names no corners ("sort the blocks by color
    into corners") succeeds with any one-colour-per-corner assignment; `unnamed` says which one
    the task's sub-goals (and so the expert) use: "cheapest", the least total block-to-corner
    distance (the benchmark's), or "fixed", C.SORT_FIXED_ASSIGNMENT whatever the board. The fixed
    map is for planner training data: a planner can learn a convention, not compute a matching."""

    family = "sort"

    def __init__(self, rng: np.random.Generator, num_blocks: int = 8, unnamed: str = "cheapest"):
        if unnamed not in C.SORT_UNNAMED:
            raise ValueError(f"unnamed must be one of {C.SORT_UNNAMED}, got {unnamed!r}")
        super().__init__(rng, num_blocks)
        self.unnamed = unnamed

    def _reset(self, state: SceneState) -> TaskInfo:
        colors = sorted({n.split()[0] for n in state.blocks})
        if self.rng.random() < 0.5:
            self.any_assignment = True
            chosen = colors
            self.assignment = (self._cheapest_assignment(state, chosen) if self.unnamed == "cheapest"
                               else {c: C.SORT_FIXED_ASSIGNMENT[c] for c in chosen})
            text = "sort the blocks by color into corners"
        else:
            self.any_assignment = False
            k = int(self.rng.integers(2, len(colors) + 1))
            chosen = [colors[i] for i in self.rng.permutation(len(colors))[:k]]
            corners = [SORT_CORNER_NAMES[i] for i in self.rng.permutation(len(SORT_CORNER_NAMES))[:k]]
            self.assignment = dict(zip(chosen, corners))
            parts = [f"the {c} blocks in the {self.assignment[c]}" for c in chosen]
            text = "put " + (", ".join(parts[:-1]) + " and " + parts[-1] if len(parts) > 1 else parts[0])
        self.colors = chosen
        # Order: colour groups as named; inside a group the block nearer its corner first.
        self.order = []
        for c in chosen:
            group = [n for n in state.blocks if n.split()[0] == c]
            centre = corner_center(self.assignment[c])
            self.order += sorted(group, key=lambda n: dist(state.xy(n), centre))
        subgoals = [f"push the {n} to the {self.assignment[n.split()[0]]}" for n in self.order]
        budget = C.SORT_STEPS_PER_BLOCK * len(self.order)
        goal = {"assignment": dict(self.assignment), "any_assignment": self.any_assignment,
                "order": list(self.order), "step_budget": budget, "threshold": C.SORT_SUCCESS,
                "unnamed": self.unnamed}
        return self.make_info(text, goal, subgoals)

    def _cheapest_assignment(self, state, colors) -> dict[str, str]:
        best = None
        for corners in itertools.permutations(SORT_CORNER_NAMES, len(colors)):
            cost = sum(dist(state.xy(n), corner_center(k))
                       for c, k in zip(colors, corners) for n in state.blocks if n.split()[0] == c)
            if best is None or cost < best[0]:
                best = (cost, dict(zip(colors, corners)))
        return best[1]

    @staticmethod
    def block_in_corner(state, block: str, corner: str) -> bool:
        return dist(state.xy(block), corner_center(corner)) < C.SORT_SUCCESS

    def _assignments(self):
        """The colour-to-corner maps the request accepts: its own, or, for a request that names no
        corners, every one-colour-per-corner map (lazily: success stops at the first that holds)."""
        if not self.any_assignment:
            yield self.assignment
            return
        for corners in itertools.permutations(SORT_CORNER_NAMES, len(self.colors)):
            yield dict(zip(self.colors, corners))

    def _in_place(self, state, assignment):
        return (self.block_in_corner(state, n, assignment[n.split()[0]])
                for n in state.blocks if n.split()[0] in assignment)

    def success(self, state):
        return any(all(self._in_place(state, a)) for a in self._assignments())

    def _best_assignment(self, state) -> dict[str, str]:
        """The accepted map that places most blocks (a planner may use another map than the task's
        sub-goals for a request that names no corners)."""
        return max(self._assignments(), key=lambda a: sum(self._in_place(state, a)))

    def subgoals_done(self, state) -> int:
        """Blocks in their colour's corner, under the accepted map that places most."""
        return sum(self._in_place(state, self._best_assignment(state)))

    def stranded_blocks(self, state) -> list[str]:
        """Blocks beyond reach and out of their corner under the map that places most. A corner
        region reaches past the board edge, so a placed block may lie beyond reach and still count."""
        best = self._best_assignment(state)
        return [n for n in state.blocks if n.split()[0] in best and not reachable(state.xy(n))
                and not self.block_in_corner(state, n, best[n.split()[0]])]

    def subgoal_index(self, state):
        for i, n in enumerate(self.order):
            if not self.block_in_corner(state, n, self.assignment[n.split()[0]]):
                return i
        return len(self.order) - 1

    def current_block(self, state) -> str:
        return self.order[self.subgoal_index(state)]

    def target_xy(self, state):
        block = self.current_block(state)
        return corner_center(self.assignment[block.split()[0]])
