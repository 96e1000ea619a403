"""Episode arrays read from disk without holding a file open per array.

A memory map keeps its file descriptor for as long as it lives, so a dataset of a few thousand
episodes mapped array by array runs into the process's open-file limit (each episode has 5-7
arrays; the soft limit is often 1024). Small arrays (actions, positions) are read into memory;
frame stacks become `FrameFile`s, which map their file only while one index is being read.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


class FrameFile:
    """A (T, ...) .npy array on disk: `shape`, `dtype`, `len()`, `ff[i]` / `ff[a:b]` (copies), and
    `np.asarray(ff)` (the whole array in memory)."""

    def __init__(self, path):
        self.path = Path(path)
        mapped = np.load(self.path, mmap_mode="r")
        self.shape, self.dtype = tuple(mapped.shape), mapped.dtype
        del mapped

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, index):
        mapped = np.load(self.path, mmap_mode="r")
        try:
            return np.array(mapped[index], copy=True)
        finally:
            del mapped  # unmaps (and closes) now, not at the next garbage collection

    def __array__(self, dtype=None, copy=None):
        array = np.load(self.path)
        return array if dtype is None else array.astype(dtype, copy=False)

    def __repr__(self) -> str:
        return f"FrameFile({str(self.path)!r}, shape={self.shape}, dtype={self.dtype})"


def load_episode_arrays(directory, names, frame_names, optional=()) -> dict:
    """{name: array} for `names` (and each of `optional` whose file exists): FrameFile for those in
    `frame_names`, an in-memory array for the rest. No file stays open."""
    d = Path(directory)
    present = list(names) + [n for n in optional if (d / f"{n}.npy").exists()]
    return {n: FrameFile(d / f"{n}.npy") if n in frame_names else np.load(d / f"{n}.npy") for n in present}
