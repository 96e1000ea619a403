"""The Panda tasks: CALVIN-style success checks comparing the subtask's start state with now.

Each task has a `category` (a chain never repeats one), a symbolic `precondition` / `effect` used by
the chain sampler, and `success(start, now)` on two `SceneState`s. Thresholds follow
benchmarks_spec.md; "left" is +y (the robot's left), rotating left is +yaw.

    task = make_task("open_drawer")
    task.success(start_state, current_state) -> bool
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sim_bridge.panda import constants as C
from sim_bridge.panda.state import SceneState, yaw_change

PUSH_DISTANCE = 0.10  # |Δy| beyond this, block still on the table surface
PUSH_MAX_RISE = 0.01  # a pushed block may not have been lifted
LIFT_HEIGHT = 0.05  # Δz beyond this with only the gripper touching
ROTATE_ANGLE = np.deg2rad(60)  # |Δyaw| beyond this
ROTATE_MAX_TILT = np.deg2rad(30)  # |roll|, |pitch| below this at the end
ROTATE_MAX_SHIFT = 0.10  # block centre moved at most this far (xy)
DRAWER_DISTANCE = 0.12
SLIDER_DISTANCE = 0.15
DRAWER_OPEN_ABOVE = C.DRAWER_TRAVEL / 2  # symbolic: the drawer counts as open past half travel
SLIDER_LEFT_ABOVE = C.SLIDER_TRAVEL / 2


@dataclass(frozen=True)
class Symbolic:
    """Discrete scene state the chain sampler reasons on."""

    drawer_open: bool
    slider_left: bool
    led: bool
    light: bool
    blocks: tuple  # ((name, location), ...); location: "table" | "held" | "drawer" | "on_<block>"

    def loc(self, name: str) -> str:
        return dict(self.blocks)[name]

    def with_block(self, name: str, location: str) -> "Symbolic":
        return replace(self, blocks=tuple((n, location if n == name else v) for n, v in self.blocks))

    def covered(self, name: str) -> bool:
        return any(v == f"on_{name}" for _, v in self.blocks)

    def released(self) -> "Symbolic":
        """What experts do before any task that does not use a held block: set it down."""
        return replace(self, blocks=tuple((n, "table" if v == "held" else v) for n, v in self.blocks))


def symbolic_of(state: SceneState) -> Symbolic:
    """The discrete reading of a physical state."""
    blocks = []
    for name, b in state.blocks.items():
        below = [o for o in state.blocks if o in b.contacts and state.blocks[o].pos[2] < b.pos[2] - 0.01]
        if "gripper" in b.contacts and "table" not in b.contacts and not below:
            where = "held"
        elif "drawer" in b.contacts:
            where = "drawer"
        elif below and "table" not in b.contacts:
            where = f"on_{below[0]}"
        else:
            where = "table"
        blocks.append((name, where))
    return Symbolic(state.drawer > DRAWER_OPEN_ABOVE, state.slider > SLIDER_LEFT_ABOVE,
                    bool(state.led), bool(state.light), tuple(blocks))


class Task:
    """Base class: a named subtask with a category, a precondition, an effect and a success check."""

    category = ""
    uses_held_block = False  # False: experts set any held block down first (see Symbolic.released)

    def __init__(self, name: str):
        self.name = name

    def precondition(self, sym: Symbolic) -> bool:
        raise NotImplementedError

    def effect(self, sym: Symbolic) -> Symbolic:
        raise NotImplementedError

    def success(self, start: SceneState, now: SceneState) -> bool:
        raise NotImplementedError

    def prepare(self, sym: Symbolic) -> Symbolic:
        return sym if self.uses_held_block else sym.released()

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


class BlockTask(Task):
    def __init__(self, name: str, block: str, direction: int = 0):
        super().__init__(name)
        self.block = block
        self.direction = direction  # +1 left, -1 right, 0 none

    def precondition(self, sym):
        sym = self.prepare(sym)
        return sym.loc(self.block) == "table" and not sym.covered(self.block)

    def effect(self, sym):
        return self.prepare(sym)


class PushBlock(BlockTask):
    category = "push_block"

    def success(self, start, now):
        b0, b1 = start.block(self.block), now.block(self.block)
        moved = self.direction * (b1.pos[1] - b0.pos[1])
        return bool(moved > PUSH_DISTANCE and "table" in b1.contacts and b1.pos[2] - b0.pos[2] < PUSH_MAX_RISE)


class LiftBlock(BlockTask):
    category = "lift_block"

    def effect(self, sym):
        return self.prepare(sym).with_block(self.block, "held")

    def success(self, start, now):
        b0, b1 = start.block(self.block), now.block(self.block)
        return bool(b1.pos[2] - b0.pos[2] > LIFT_HEIGHT and b1.contacts == frozenset({"gripper"}))


class RotateBlock(BlockTask):
    category = "rotate_block"

    def success(self, start, now):
        b0, b1 = start.block(self.block), now.block(self.block)
        turned = self.direction * yaw_change(b0.yaw, b1.yaw)
        upright = abs(b1.euler[0]) < ROTATE_MAX_TILT and abs(b1.euler[1]) < ROTATE_MAX_TILT
        shift = float(np.linalg.norm(b1.pos[:2] - b0.pos[:2]))
        return bool(turned > ROTATE_ANGLE and upright and shift <= ROTATE_MAX_SHIFT)


class PlaceInDrawer(BlockTask):
    category = "place_in_drawer"
    uses_held_block = True

    def precondition(self, sym):
        empty = all(v != "drawer" for _, v in sym.blocks)
        return sym.drawer_open and empty and sym.loc(self.block) in ("table", "held") and not sym.covered(self.block)

    def effect(self, sym):
        return sym.released().with_block(self.block, "drawer")

    def success(self, start, now):
        b0, b1 = start.block(self.block), now.block(self.block)
        return bool("drawer" not in b0.contacts and "drawer" in b1.contacts and "gripper" not in b1.contacts)


class StackBlock(BlockTask):
    category = "stack_block"
    uses_held_block = True

    def __init__(self, name, block, base):
        super().__init__(name, block)
        self.base = base

    def precondition(self, sym):
        top_ok = sym.loc(self.block) in ("table", "held") and not sym.covered(self.block)
        return top_ok and sym.loc(self.base) == "table" and not sym.covered(self.base)

    def effect(self, sym):
        return sym.released().with_block(self.block, f"on_{self.base}")

    def _resting(self, state):
        top, base = state.block(self.block), state.block(self.base)
        return self.base in top.contacts and top.pos[2] > base.pos[2] + 0.01

    def success(self, start, now):
        # Touching side by side at the start is fine; already stacked is not.
        alone = not ({"gripper", "table"} & now.block(self.block).contacts)
        return bool(not self._resting(start) and self._resting(now) and alone)


class FixtureTask(Task):
    """Drawer, sliding door, LED, light: a joint or lamp that must change in one direction."""

    def __init__(self, name, category, field, direction):
        super().__init__(name)
        self.category = category
        self.field = field  # SceneState / Symbolic field it acts on
        self.direction = direction  # +1 open/left/on, -1 close/right/off

    _SYMBOLIC = {"drawer": "drawer_open", "slider": "slider_left", "led": "led", "light": "light"}
    _DISTANCE = {"drawer": DRAWER_DISTANCE, "slider": SLIDER_DISTANCE}

    def precondition(self, sym):
        return getattr(sym.released(), self._SYMBOLIC[self.field]) == (self.direction < 0)

    def effect(self, sym):
        return replace(sym.released(), **{self._SYMBOLIC[self.field]: self.direction > 0})

    def success(self, start, now):
        before, after = getattr(start, self.field), getattr(now, self.field)
        if self.field in self._DISTANCE:
            return bool(self.direction * (after - before) >= self._DISTANCE[self.field])
        return bool(before == (self.direction < 0) and after == (self.direction > 0))


def _build_registry() -> dict:
    tasks = {}
    for c in C.BLOCK_NAMES:
        for d, sign in (("left", 1), ("right", -1)):
            tasks[f"push_{c}_block_{d}"] = PushBlock(f"push_{c}_block_{d}", c, sign)
            tasks[f"rotate_{c}_block_{d}"] = RotateBlock(f"rotate_{c}_block_{d}", c, sign)
        tasks[f"lift_{c}_block"] = LiftBlock(f"lift_{c}_block", c)
        tasks[f"place_{c}_block_in_drawer"] = PlaceInDrawer(f"place_{c}_block_in_drawer", c)
        for o in C.BLOCK_NAMES:
            if o != c:
                name = f"stack_{c}_block_on_{o}_block"
                tasks[name] = StackBlock(name, c, o)
    for name, cat, fld, sign in (
        ("open_drawer", "drawer", "drawer", 1), ("close_drawer", "drawer", "drawer", -1),
        ("move_slider_left", "slider", "slider", 1), ("move_slider_right", "slider", "slider", -1),
        ("turn_on_led", "led", "led", 1), ("turn_off_led", "led", "led", -1),
        ("turn_on_lightbulb", "light", "light", 1), ("turn_off_lightbulb", "light", "light", -1),
    ):
        tasks[name] = FixtureTask(name, cat, fld, sign)
    return tasks


TASKS = _build_registry()
TASK_NAMES = tuple(sorted(TASKS))
CATEGORIES = tuple(sorted({t.category for t in TASKS.values()}))


def make_task(name: str) -> Task:
    """The task called `name`; unknown names raise ValueError listing the valid ones."""
    if name not in TASKS:
        raise ValueError(f"unknown panda task {name!r}; valid: {', '.join(TASK_NAMES)}")
    return TASKS[name]
