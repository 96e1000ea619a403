"""Panda demonstration datasets: the layout of sim_bridge/dataset.py with 7-DoF arrays.

Format (version 2, robot "panda"), one directory per episode:

    DIR/<task>/ep_<seed:06d>/
        rgb_static.npy   (T, s, s, 3) uint8   static camera frame each action answered (resized to s)
        rgb_gripper.npy  (T, g, g, 3) uint8   wrist camera frame each action answered (resized to g)
        actions.npy      (T, 7) float32       the expert's 7-D action in [-1, 1] (gripper ±1)
        proprio.npy      (T, 15) float32      constants.PROPRIO_FIELDS
        target.npy       (T, 6) float32       commanded TCP target (xyz, euler) at each frame
                                              (version 2 recordings; version 1 has none)
        waypoint.npy     (T, 4) float32       the expert's phase goal (x, y, z, yaw; Expert.waypoint),
                                              a privileged auxiliary target (version 2 recordings)
        meta.json        robot, family (= task), category, seed, instruction, success, steps,
                         static_size, gripper_size, low_level_instructions (T str), stages (T str),
                         clip_count, format_version

Written under a temporary name and renamed when complete (a rerun skips finished episodes).
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim_bridge.episode_files import EpisodeDirectory

FORMAT_VERSION = 2
ARRAYS = ("rgb_static", "rgb_gripper", "actions", "proprio")


def episode_dir(root, task: str, seed: int) -> Path:
    return Path(root) / task / f"ep_{seed:06d}"


def write_episode(root, record, static_size: int, gripper_size: int) -> Path:
    """Write one recorded PandaEpisodeRecord atomically; returns its directory."""
    from lcb_ros.image_ops import resize_rgb
    from sim_bridge.panda.tasks import make_task

    final = episode_dir(root, record.family, record.seed)
    tmp = final.parent / f".tmp_{final.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    np.save(tmp / "rgb_static.npy", np.stack([resize_rgb(f, static_size, static_size) for f in record.static]))
    np.save(tmp / "rgb_gripper.npy", np.stack([resize_rgb(f, gripper_size, gripper_size) for f in record.gripper]))
    np.save(tmp / "actions.npy", np.stack(record.actions).astype(np.float32))  # (T, 7)
    np.save(tmp / "proprio.npy", np.stack(record.proprio).astype(np.float32))  # (T, 15)
    # recorded episodes always have these; hand-built records may not
    for name, values in (("target", record.target), ("waypoint", record.waypoints)):  # (T, 6), (T, 4)
        if values:
            if len(values) != len(record.actions):
                raise ValueError(f"record has {len(values)} {name} rows for {len(record.actions)} actions")
            np.save(tmp / f"{name}.npy", np.stack(values).astype(np.float32))
    meta = {
        "format_version": FORMAT_VERSION, "robot": "panda", "family": record.family,
        "category": make_task(record.family).category, "seed": record.seed,
        "instruction": record.instruction, "success": bool(record.success), "steps": record.steps,
        "static_size": static_size, "gripper_size": gripper_size, "clip_count": record.clip_count,
        "action_noise": record.action_noise,
        "low_level_instructions": [record.instruction] * record.steps, "stages": record.stages,
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    os.replace(tmp, final)
    return final


@dataclass
class PandaEpisode:
    """One demonstration: frames on disk (sim_bridge.episode_files.FrameFile), the rest in memory."""

    rgb_static: np.ndarray  # (T, s, s, 3) uint8; a FrameFile when read from a dataset
    rgb_gripper: np.ndarray  # (T, g, g, 3) uint8; a FrameFile when read from a dataset
    actions: np.ndarray  # (T, 7) float32
    proprio: np.ndarray  # (T, 15) float32
    instruction: str
    low_level_instructions: list
    stages: list
    family: str
    seed: int
    success: bool
    meta: dict
    target: np.ndarray | None = None  # (T, 6) float32 commanded TCP target; None in version-1 episodes
    waypoint: np.ndarray | None = None  # (T, 4) float32 expert phase goal; None in version-1 episodes

    def __len__(self) -> int:
        return len(self.actions)


class PandaEpisodeDataset(EpisodeDirectory):
    """All Panda episodes under DIR, sorted by (task, seed); ds[i] -> PandaEpisode (frames read on
    access); see EpisodeDirectory."""

    episode_class = PandaEpisode
    arrays, frame_arrays, optional_arrays = ARRAYS, ("rgb_static", "rgb_gripper"), ("target", "waypoint")

    def __init__(self, root, tasks=None, successful_only: bool = True):
        super().__init__(root, families=tasks, successful_only=successful_only)

    def keep(self, meta: dict) -> bool:
        return meta.get("robot") == "panda"


# --- parallel generation -------------------------------------------------------------------
_WORKER_ENV = None


def _init_worker() -> None:
    global _WORKER_ENV
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig

    _WORKER_ENV = PandaEnv(PandaEnvConfig(render=True))


def _generate_one(job) -> tuple[str, int, bool, int]:
    from sim_bridge.panda.oracle import run_expert_episode

    root, task, seed, static_size, gripper_size, action_noise = job
    record = run_expert_episode(_WORKER_ENV, task, seed, record=True, action_noise=action_noise)
    write_episode(root, record, static_size, gripper_size)
    return task, seed, record.success, record.steps


def generate(root, tasks, episodes: int, seed: int, workers: int = 2, static_size: int = 100,
             gripper_size: int = 84, progress: bool = True, action_noise: float = 0.0) -> dict:
    """Write `episodes` expert episodes per task (seeds seed..seed+episodes-1), skipping episodes
    already on disk; action_noise as in oracle.play_expert. Returns counts: written, skipped,
    successes, steps."""
    import multiprocessing as mp

    from tqdm import tqdm

    for name, value in (("episodes", episodes), ("workers", workers), ("static_size", static_size),
                        ("gripper_size", gripper_size)):
        if not isinstance(value, int) or value <= 0:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if not (action_noise >= 0.0 and np.isfinite(action_noise)):
        raise ValueError(f"action_noise must be a finite value >= 0, got {action_noise!r}")
    root = Path(root)
    jobs, skipped = [], 0
    for task in tasks:
        for s in range(seed, seed + episodes):
            if episode_dir(root, task, s).exists():
                skipped += 1
            else:
                jobs.append((str(root), task, s, static_size, gripper_size, float(action_noise)))
    stats = {"written": 0, "skipped": skipped, "successes": 0, "steps": 0}
    if not jobs:
        return stats
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", disable=not progress)
    pool = None
    if workers == 1:
        _init_worker()
        results = map(_generate_one, jobs)
    else:
        pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker)
        results = pool.imap_unordered(_generate_one, jobs)
    try:
        for _, _, success, steps in results:
            stats["written"] += 1
            stats["successes"] += int(success)
            stats["steps"] += steps
            bar.update(1)
    finally:
        bar.close()
        if pool is not None:
            pool.close()
            pool.join()
    return stats
