"""The six Language-Table task families (goal sampling, phrasing and success of the spec)."""
from __future__ import annotations

import numpy as np

from sim_bridge import constants as C
from sim_bridge.env_types import SceneState, TaskInfo
from sim_bridge.tasks.base import BoardRejected, Task, dist

PUSH_VERBS = ("push", "move", "slide", "put")
TO_PREPOSITIONS = ("to", "towards", "close to", "next to")
ABSOLUTE_PHRASES = {
    "top": ("top of the board", "top edge of the board", "top"),
    "top left": ("top left corner", "top left of the board"),
    "top right": ("top right corner", "top right of the board"),
    "center": ("center of the board", "center", "middle of the board"),
    "center left": ("left side of the board", "left edge of the board", "center left"),
    "center right": ("right side of the board", "right edge of the board", "center right"),
    "bottom": ("bottom of the board", "bottom edge of the board", "bottom"),
    "bottom left": ("bottom left corner", "bottom left of the board"),
    "bottom right": ("bottom right corner", "bottom right of the board"),
}
RELATIVE_VERBS = ("move", "push", "slide")
RELATIVE_PHRASES = {
    "up": ("up", "upwards"),
    "down": ("down", "downwards"),
    "left": ("to the left", "left"),
    "right": ("to the right", "right"),
    "up left": ("up and to the left", "diagonally up and left"),
    "up right": ("up and to the right", "diagonally up and right"),
    "down left": ("down and to the left", "diagonally down and left"),
    "down right": ("down and to the right", "diagonally down and right"),
}
SLIGHT_WORDS = ("slightly", "a bit", "a little")
NEXT_TO_PHRASES = {
    "up": ("above", "to the top of"),
    "down": ("below", "to the bottom of"),
    "left": ("to the left of", "on the left side of"),
    "right": ("to the right of", "on the right side of"),
    "up left": ("diagonally up and to the left of", "to the top left of"),
    "up right": ("diagonally up and to the right of", "to the top right of"),
    "down left": ("diagonally down and to the left of", "to the bottom left of"),
    "down right": ("diagonally down and to the right of", "to the bottom right of"),
}
SEPARATE_VERBS = ("pull the {A} apart from", "move the {A} away from", "separate the {A} from")
POINT_TEMPLATES = ("point at the {A}", "move your arm to the {A}", "point your arm at the {A}")


def next_to_offset(direction: str) -> np.ndarray:
    """Offset from B: 0.08 along an axis, (±0.04, ±0.04) on a diagonal."""
    dx, dy = C.DIRECTIONS[direction]
    if dx != 0 and dy != 0:
        return np.sign([dx, dy]) * C.NEXT_TO_DIAGONAL_OFFSET
    return np.array([dx, dy]) * C.NEXT_TO_AXIS_OFFSET


def in_sampling_box(xy) -> bool:
    return C.SAMPLE_X_MIN <= xy[0] <= C.SAMPLE_X_MAX and C.SAMPLE_Y_MIN <= xy[1] <= C.SAMPLE_Y_MAX


class BlockToBlock(Task):
    family = "block_to_block"

    def _reset(self, state: SceneState) -> TaskInfo:
        names = list(state.blocks)
        a, b = (names[i] for i in self.rng.permutation(len(names))[:2])
        if dist(state.xy(a), state.xy(b)) < C.BLOCK_TO_BLOCK_MIN_START:
            raise BoardRejected("blocks too close")
        self.block, self.other = a, b
        text = (f"{self.choice(PUSH_VERBS)} the {self.name(a, state)} "
                f"{self.choice(TO_PREPOSITIONS)} the {self.name(b, state)}")
        return self.make_info(text, {"block": a, "target_block": b})

    def success(self, state):
        return dist(state.xy(self.block), state.xy(self.other)) < C.BLOCK_TO_BLOCK_SUCCESS

    def target_xy(self, state):
        return state.xy(self.other)


class BlockToAbsoluteLocation(Task):
    family = "block_to_absolute_location"

    def _reset(self, state):
        self.block = self.choice(list(state.blocks))
        self.location = self.choice(list(C.ABSOLUTE_LOCATIONS))
        self.spot = np.array(C.ABSOLUTE_LOCATIONS[self.location])
        self.threshold = C.ABSOLUTE_CENTER_SUCCESS if self.location == "center" else C.ABSOLUTE_SUCCESS
        text = (f"{self.choice(PUSH_VERBS)} the {self.name(self.block, state)} "
                f"to the {self.choice(ABSOLUTE_PHRASES[self.location])}")
        return self.make_info(text, {"block": self.block, "location": self.location,
                                     "target_xy": self.spot.tolist(), "threshold": self.threshold})

    def success(self, state):
        return dist(state.xy(self.block), self.spot) < self.threshold

    def target_xy(self, state):
        return self.spot


class BlockToRelativeLocation(Task):
    family = "block_to_relative_location"

    def _reset(self, state):
        self.block = self.choice(list(state.blocks))
        start = state.xy(self.block)
        options = [(d, m) for d in C.DIRECTIONS for m in C.RELATIVE_MAGNITUDES]
        for k in self.rng.permutation(len(options)):
            direction, magnitude = options[k]
            target = start + np.array(C.DIRECTIONS[direction]) * C.RELATIVE_MAGNITUDES[magnitude]
            if in_sampling_box(target):
                break
        else:
            raise BoardRejected("no relative target inside the board")
        self.target = target
        slight = f"{self.choice(SLIGHT_WORDS)} " if magnitude == "slight" else ""
        text = (f"{self.choice(RELATIVE_VERBS)} the {self.name(self.block, state)} "
                f"{slight}{self.choice(RELATIVE_PHRASES[direction])}")
        return self.make_info(text, {"block": self.block, "direction": direction,
                                     "magnitude": C.RELATIVE_MAGNITUDES[magnitude],
                                     "target_xy": target.tolist()})

    def success(self, state):
        return dist(state.xy(self.block), self.target) < C.RELATIVE_SUCCESS

    def target_xy(self, state):
        return self.target


class BlockNextToBlock(Task):
    family = "block_next_to_block"

    def _reset(self, state):
        names = list(state.blocks)
        a, b = (names[i] for i in self.rng.permutation(len(names))[:2])
        self.block, self.other = a, b
        self.fixed = (b,)
        self.direction = self.choice(list(C.DIRECTIONS))
        self.offset = next_to_offset(self.direction)
        self.other_start = state.xy(b).copy()
        text = (f"{self.choice(PUSH_VERBS)} the {self.name(a, state)} "
                f"{self.choice(NEXT_TO_PHRASES[self.direction])} the {self.name(b, state)}")
        return self.make_info(text, {"block": a, "target_block": b, "direction": self.direction,
                                     "offset": self.offset.tolist()})

    def success(self, state):
        b = state.xy(self.other)
        if dist(b, self.other_start) >= C.NEXT_TO_MAX_TARGET_MOTION:
            return False
        a = state.xy(self.block)
        return any(dist(a, b + s * self.offset) < C.NEXT_TO_SUCCESS for s in C.NEXT_TO_SCALES)

    def target_xy(self, state):
        return state.xy(self.other) + 0.85 * self.offset  # middle of the accepted segment


class Separate(Task):
    family = "separate"

    def _reset(self, state):
        best = None
        for name, xy in state.blocks.items():
            near = [(dist(xy, q), n) for n, q in state.blocks.items()
                    if n != name and dist(xy, q) < C.SEPARATE_NEIGHBOUR_DIST]
            if near:
                score = float(np.mean([d for d, _ in near]))
                if best is None or score < best[0]:
                    best = (score, name, [n for _, n in sorted(near)])
        if best is None:
            raise BoardRejected("no block has a neighbour")
        _, self.block, self.avoid = best
        a = self.name(self.block, state)
        if len(self.avoid) == 1:
            others = f"the {self.name(self.avoid[0], state)}"
        elif len(self.avoid) == 2:
            others = f"the {self.name(self.avoid[0], state)} and {self.name(self.avoid[1], state)}"
        else:
            others = "the group"
        text = f"{self.choice(SEPARATE_VERBS).format(A=a)} {others}"
        return self.make_info(text, {"block": self.block, "avoid": list(self.avoid)})

    def target_xy(self, state):
        centroid = np.mean([state.xy(n) for n in self.avoid], axis=0)
        away = state.xy(self.block) - centroid
        norm = np.linalg.norm(away)
        unit = away / norm if norm > 1e-9 else np.array([1.0, 0.0])
        return centroid + C.SEPARATE_PUSH_DIST * unit

    def success(self, state):
        return dist(state.xy(self.block), self.target_xy(state)) < C.SEPARATE_SUCCESS


class PointToBlock(Task):
    family = "point_to_block"

    def _reset(self, state):
        self.block = self.choice(list(state.blocks))
        if dist(state.xy(self.block), state.effector_target_xy) < C.POINT_MIN_START:
            raise BoardRejected("block under the effector")
        self.fixed = (self.block,)
        text = self.choice(POINT_TEMPLATES).format(A=self.name(self.block, state))
        return self.make_info(text, {"block": self.block})

    def success(self, state):
        return dist(state.effector_target_xy, state.xy(self.block)) < C.POINT_SUCCESS

    def target_xy(self, state):
        return state.xy(self.block)
