"""Task base class, board rejection and the block naming rule shared by every family."""
from __future__ import annotations

import numpy as np

from sim_bridge import constants as C
from sim_bridge.env_types import SceneState, TaskInfo


class BoardRejected(Exception):
    """The sampled board cannot host this task (already solved, no valid goal): resample it."""


def reachable(xy, slack: float = 0.015) -> bool:
    """A block this close to the board (or on it) still has a side the effector can push from."""
    return (C.X_MIN - slack < xy[0] < C.X_MAX + slack) and (C.Y_MIN - slack < xy[1] < C.Y_MAX + slack)


def referring_names(name: str, all_names) -> list[str]:
    """Ways to name a block: "{colour} {shape}" always; "{colour} block" when the colour is
    unique on the table; "{shape}" when the shape is unique."""
    color, shape = name.split()
    colors = [n.split()[0] for n in all_names]
    shapes = [n.split()[1] for n in all_names]
    names = [name]
    if colors.count(color) == 1:
        names.append(f"{color} block")
    if shapes.count(shape) == 1:
        names.append(shape)
    return names


class Task:
    """One task family. `reset(state)` samples a goal for the board (or raises BoardRejected);
    `reward(state)` returns (reward, success) and may recompute moving targets from the state.

    Attributes read by experts (privileged): `block` (the block to move, or None), `fixed`
    (blocks that must not move), and `target_xy(state)` (where `block` should go now).
    """

    family = ""

    def __init__(self, rng: np.random.Generator, num_blocks: int = 8):
        self.rng = rng
        self.num_blocks = num_blocks
        self.block: str | None = None
        self.fixed: tuple[str, ...] = ()
        self.info: TaskInfo | None = None

    def reset(self, state: SceneState) -> TaskInfo:
        info = self._reset(state)
        if self.reward(state)[1]:
            raise BoardRejected(f"{self.family}: board already solved")
        self.info = info
        return info

    def _reset(self, state: SceneState) -> TaskInfo:
        raise NotImplementedError

    def reward(self, state: SceneState) -> tuple[float, bool]:
        success = self.success(state)
        return (1.0 if success else 0.0), success

    def success(self, state: SceneState) -> bool:
        raise NotImplementedError

    def target_xy(self, state: SceneState) -> np.ndarray:
        raise NotImplementedError

    def subgoal_index(self, state: SceneState) -> int:
        """Index of the current ground-truth sub-goal (single-step families: always 0)."""
        return 0

    def subgoals_done(self, state: SceneState) -> int:
        """How many of the task's sub-goals hold on this board: what a failed episode got done
        (single-step families: 1 on success, else 0)."""
        return int(self.success(state))

    def stranded_blocks(self, state: SceneState) -> list[str]:
        """Blocks beyond the effector's reach (it is confined to the board) that the task may still
        need: once one is, the episode cannot be solved. Here every block beyond reach counts."""
        return [n for n in state.blocks if not reachable(state.xy(n))]

    def low_level_instruction(self, index: int) -> str:
        subgoals = self.info.low_level_instructions
        return subgoals[min(index, len(subgoals) - 1)]

    # --- helpers --------------------------------------------------------------------------
    def choice(self, options):
        return options[int(self.rng.integers(len(options)))]

    def name(self, block: str, state: SceneState) -> str:
        return self.choice(referring_names(block, list(state.blocks)))

    def make_info(self, instruction: str, goal: dict, subgoals: list[str] | None = None) -> TaskInfo:
        return TaskInfo(family=self.family, instruction=instruction,
                        low_level_instructions=subgoals or [instruction], goal=goal)


def dist(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))
