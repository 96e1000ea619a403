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


def make_task(family: str, rng: np.random.Generator, num_blocks: int = 8,
              sort_unnamed: str = "cheapest") -> Task:
    """The task object of `family`, drawing all its randomness from `rng` (the env's RNG);
    sort_unnamed: Sort's assignment for a request that names no corners (Sort's docstring)."""
    if family not in TASK_CLASSES:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(FAMILIES)}")
    if family == "sort":
        return Sort(rng, num_blocks=num_blocks, unnamed=sort_unnamed)
    return TASK_CLASSES[family](rng, num_blocks=num_blocks)


__all__ = ["BoardRejected", "Task", "TASK_CLASSES", "make_task", "referring_names"]
