"""Demonstration datasets: parallel, resumable writer and a reader (frames stay on disk until read).

Format (version 2), one directory per episode:

    DIR/<family>/ep_<seed:06d>/
        rgb.npy                 (T, h, w, 3) uint8   camera frame each action answered, resized
                                                     with lcb_ros.image_ops.resize_rgb to h x w
        actions.npy             (T, 2) float32       Δxy in metres (the expert's command)
        effector_xy.npy         (T, 2) float32       measured effector position
        effector_target_xy.npy  (T, 2) float32       commanded target before the action
        goal_xy.npy             (T, 4) float32       xy of the block the expert moves and of its
                                                     goal (NaN when none); version 2 on, optional
        blocks_xy.npy           (T, 8, 2) float32    xy of every block of constants.BLOCKS_8 (NaN
                                                     when not on the table); version 2 on, optional
        meta.json               family, seed, instruction, success, steps, num_blocks,
                                image_size [w, h], low_level_instructions (T str), stages (T str),
                                subgoals (ordered sub-goal list), goal (task goal), clip_count,
                                action_noise, expert_routes, format_version

`actions` are the expert's labels; with action_noise > 0 the executed action was label + Gaussian
noise of that std (so effector_target_xy[t+1] - effector_target_xy[t] differs from actions[t]).

An episode is written under a temporary name and renamed when complete: a killed run leaves no
half episode, and a rerun skips every `ep_*` that exists (resume). Failed expert episodes are
written too (meta.success = false); the reader skips them unless asked.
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
ARRAYS = ("rgb", "actions", "effector_xy", "effector_target_xy")
OPTIONAL_ARRAYS = ("goal_xy", "blocks_xy")  # absent from version-1 datasets


def parse_image_size(text: str) -> tuple[int, int]:
    """'160x90' -> (160, 90)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"image size must look like 160x90, got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"image size must be positive, got {text!r}")
    return w, h


def episode_dir(root, family: str, seed: int) -> Path:
    return Path(root) / family / f"ep_{seed:06d}"


def write_episode(root, record, image_size: tuple[int, int], num_blocks: int,
                  action_noise: float = 0.0, routes: str = "all") -> Path:
    """Write one expert EpisodeRecord (recorded) atomically; returns its directory."""
    from lcb_ros.image_ops import resize_rgb

    final = episode_dir(root, record.family, record.seed)
    tmp = final.parent / f".tmp_{final.name}_{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    w, h = image_size
    rgb = np.stack([resize_rgb(f, w, h) for f in record.frames])  # (T, h, w, 3)
    np.save(tmp / "rgb.npy", rgb)
    np.save(tmp / "actions.npy", np.stack(record.actions).astype(np.float32))
    np.save(tmp / "effector_xy.npy", np.stack(record.effector_xy).astype(np.float32))
    np.save(tmp / "effector_target_xy.npy", np.stack(record.effector_target_xy).astype(np.float32))
    for name in OPTIONAL_ARRAYS:  # records built by hand (tests, converters) may lack them
        if getattr(record, name, None):
            np.save(tmp / f"{name}.npy", np.stack(getattr(record, name)).astype(np.float32))
    meta = {
        "format_version": FORMAT_VERSION, "family": record.family, "seed": record.seed,
        "instruction": record.instruction, "success": bool(record.success), "steps": record.steps,
        "num_blocks": num_blocks, "image_size": [w, h], "clip_count": record.clip_count,
        "low_level_instructions": record.low_level_instructions, "stages": record.stages,
        "subgoals": record.low_level_instructions_ordered, "goal": record.task_goal,
        "action_noise": float(action_noise), "expert_routes": routes,
    }
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    os.replace(tmp, final)
    return final


@dataclass
class Episode:
    """One demonstration: frames on disk (sim_bridge.episode_files.FrameFile), the rest in memory."""

    rgb: np.ndarray  # (T, h, w, 3) uint8; a FrameFile when read from a dataset
    actions: np.ndarray  # (T, 2) float32
    effector_xy: np.ndarray  # (T, 2) float32
    effector_target_xy: np.ndarray  # (T, 2) float32
    instruction: str
    low_level_instructions: list[str]  # (T,) current sub-goal per step
    stages: list[str]  # (T,) start | regular | transition | stop
    family: str
    seed: int
    success: bool
    meta: dict
    goal_xy: np.ndarray | None = None  # (T, 4) float32, or None in version-1 datasets
    blocks_xy: np.ndarray | None = None  # (T, 8, 2) float32, or None in version-1 datasets

    def __len__(self) -> int:
        return len(self.actions)


class EpisodeDataset(EpisodeDirectory):
    """All pushing episodes under DIR (any family sub-directory), sorted by (family, seed); see
    EpisodeDirectory for len / ds[i] -> Episode / step_index / num_steps."""

    episode_class = Episode
    arrays, frame_arrays, optional_arrays = ARRAYS, ("rgb",), OPTIONAL_ARRAYS


def generate(root, families, episodes: int, seed: int, workers: int = 2,
             image_size: tuple[int, int] = (160, 90), num_blocks: int = 8, progress: bool = True,
             action_noise: float = 0.0, routes: str = "all", sort_unnamed: str = "cheapest") -> dict:
    """Write expert episodes in parallel worker processes; see sim_bridge.dataset_gen.generate."""
    from sim_bridge.dataset_gen import generate as _generate

    return _generate(root, families, episodes, seed, workers=workers, image_size=image_size,
                     num_blocks=num_blocks, progress=progress, action_noise=action_noise, routes=routes,
                     sort_unnamed=sort_unnamed)
