"""Task families as classes, built by `make_task(family, rng)`."""
from __future__ import annotations

import numpy as np

from sim_bridge.constants import FAMILIES
from sim_bridge.tasks.base import BoardRejected, Task, referring_names
from sim_bridge.tasks.basic import (BlockNextToBlock, BlockToAbsoluteLocation, BlockToBlock,
                                    BlockToRelativeLocation, PointToBlock, Separate)
from sim_bridge.tasks.higher import Reasoning, Sort

TASK_CLASSES = {cls.family: cls for cls in (
    BlockToBlock, BlockToAbsoluteLocation, BlockToRelativeLocation, BlockNextToBlock, Separate,
    PointToBlock, Reasoning, Sort)}
assert tuple(TASK_CLASSES) == FAMILIES


def make_task(family: str, rng: np.random.Generator, num_blocks: int = 8) -> Task:
    """The task object of `family`, drawing all its randomness from `rng` (the env's RNG)."""
    if family not in TASK_CLASSES:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(FAMILIES)}")
    return TASK_CLASSES[family](rng, num_blocks=num_blocks)


__all__ = ["BoardRejected", "Task", "TASK_CLASSES", "make_task", "referring_names"]
