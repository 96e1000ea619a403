"""Plain records passed between the environment, the tasks and the experts."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

STAGES = ("start", "regular", "transition", "stop")


@dataclass
class Observation:
    """What the robot sees after a reset or a step (the fields of docs/architecture.md)."""

    rgb: np.ndarray  # (H, W, 3) uint8, image-up = -x, image-right = +y
    effector_xy: np.ndarray  # (2,) float32, measured effector position
    effector_target_xy: np.ndarray  # (2,) float32, commanded target position
    instruction: str  # the request as given to the planner
    low_level_instruction: str  # current ground-truth sub-goal (== instruction for basic families)
    stage: str  # one of STAGES
    step: int  # control steps since reset


@dataclass
class TaskInfo:
    """What a task decided at reset: the request, its ordered sub-goals and the goal itself."""

    family: str
    instruction: str
    low_level_instructions: list[str]  # ordered ground-truth sub-goal instructions
    seed: int | None = None
    goal: dict = field(default_factory=dict)  # JSON-able: block names, target points, budget


@dataclass
class SceneState:
    """Privileged simulator state handed to tasks and experts (positions in the table plane)."""

    blocks: dict[str, np.ndarray]  # block name -> (2,) float64 xy
    effector_xy: np.ndarray  # (2,) measured
    effector_target_xy: np.ndarray  # (2,) commanded
    step: int = 0

    def xy(self, name: str) -> np.ndarray:
        return self.blocks[name]
