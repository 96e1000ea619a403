"""Episode arrays read from disk without holding a file open per array.

A memory map keeps its file descriptor for as long as it lives, so a dataset of a few thousand
episodes mapped array by array runs into the process's open-file limit (each episode has 5-7
arrays; the soft limit is often 1024). Small arrays (actions, positions) are read into memory;
frame stacks become `FrameFile`s, which map their file only while one index is being read.
`EpisodeDirectory` is the reader both robots' datasets build on.
"""
from __future__ import annotations

import json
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


class EpisodeDirectory:
    """Episodes under ROOT/<family>/ep_*/ (meta.json + one .npy per array), sorted by (family, seed).

    len(ds) = episodes; ds[i] -> `episode_class` (frames as FrameFile, the rest in memory);
    ds.step_index() -> (N_steps, 2) int64 of (episode, t) for uniform random access to steps.
    A robot's dataset names its arrays and episode class, and may narrow `keep(meta)`.
    """

    episode_class: type = None
    arrays: tuple[str, ...] = ()
    frame_arrays: tuple[str, ...] = ()
    optional_arrays: tuple[str, ...] = ()

    def __init__(self, root, families=None, successful_only: bool = True):
        self.root = Path(root)
        if not self.root.is_dir():
            raise ValueError(f"dataset directory {str(root)!r} does not exist")
        self.dirs, self.metas = [], []
        for meta_path in sorted(self.root.glob("*/ep_*/meta.json")):
            meta = json.loads(meta_path.read_text())
            if not self.keep(meta) or (families is not None and meta["family"] not in families):
                continue
            if successful_only and not meta["success"]:
                continue
            self.dirs.append(meta_path.parent)
            self.metas.append(meta)

    def keep(self, meta: dict) -> bool:
        return True

    def __len__(self) -> int:
        return len(self.dirs)

    def __getitem__(self, i: int):
        if not -len(self) <= i < len(self):
            raise IndexError(f"episode index {i} out of range for {len(self)} episodes")
        d, meta = self.dirs[i], self.metas[i]
        arrays = load_episode_arrays(d, self.arrays, self.frame_arrays, self.optional_arrays)
        return self.episode_class(**arrays, instruction=meta["instruction"],
                                  low_level_instructions=meta["low_level_instructions"], stages=meta["stages"],
                                  family=meta["family"], seed=meta["seed"], success=meta["success"], meta=meta)

    def step_index(self) -> np.ndarray:
        rows = [np.stack([np.full(m["steps"], i), np.arange(m["steps"])], axis=1) for i, m in enumerate(self.metas)]
        return np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 2), np.int64)

    @property
    def num_steps(self) -> int:
        return int(sum(m["steps"] for m in self.metas))
