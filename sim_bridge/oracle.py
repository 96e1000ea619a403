"""Run scripted-expert episodes: shared by `lcb sim oracle`, `lcb sim render` and dataset writing."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bridge import constants as C
from sim_bridge.experts import goal_points, make_expert


@dataclass
class EpisodeRecord:
    """One expert episode; per-step lists are aligned with the observation the action answered."""

    family: str
    seed: int
    instruction: str
    success: bool
    steps: int
    task_goal: dict
    low_level_instructions_ordered: list[str]
    frames: list[np.ndarray] = field(default_factory=list)  # (H, W, 3) uint8 per step
    actions: list[np.ndarray] = field(default_factory=list)  # (2,) float32
    effector_xy: list[np.ndarray] = field(default_factory=list)
    effector_target_xy: list[np.ndarray] = field(default_factory=list)
    goal_xy: list[np.ndarray] = field(default_factory=list)  # (4,) moved block xy + its goal xy
    blocks_xy: list[np.ndarray] = field(default_factory=list)  # (8, 2) every block, BLOCKS_8 order
    low_level_instructions: list[str] = field(default_factory=list)
    stages: list[str] = field(default_factory=list)
    clip_count: int = 0
    final_frame: np.ndarray | None = None  # observation after the last action


def run_expert_episode(env, family: str, seed: int, record: bool = False,
                       action_noise: float = 0.0, routes: str = "all") -> EpisodeRecord:
    """Reset `env` to (seed, family), let the family's expert act until done.

    action_noise > 0 executes expert action + N(0, action_noise^2) per axis (DART-style: the
    recorded action stays the expert's clean label, the states visited drift off the expert's
    path so a policy sees corrections). The noise is seeded by the episode seed. routes: the
    expert's route planning (sim_bridge.experts: "all" blocks, or only the "named" ones).
    """
    if family not in C.FAMILIES:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(C.FAMILIES)}")
    if not (action_noise >= 0.0 and np.isfinite(action_noise)):
        raise ValueError(f"action_noise must be a finite value >= 0, got {action_noise!r}")
    noise_rng = np.random.default_rng([int(seed), 0x5EED])
    obs = env.reset(seed=seed, family=family)
    expert = make_expert(family, routes)
    expert.reset(env)
    info = env.task_info
    rec = EpisodeRecord(family=family, seed=seed, instruction=info.instruction, success=False, steps=0,
                        task_goal=info.goal, low_level_instructions_ordered=list(info.low_level_instructions))
    done = False
    while not done:
        action = expert.act(env)
        if record:
            rec.frames.append(obs.rgb)
            rec.actions.append(action)
            rec.effector_xy.append(obs.effector_xy)
            rec.effector_target_xy.append(obs.effector_target_xy)
            rec.goal_xy.append(goal_points(expert, env))
            rec.blocks_xy.append(env.block_slots())
            rec.low_level_instructions.append(obs.low_level_instruction)
            rec.stages.append(obs.stage)
        executed = action
        if action_noise > 0.0:
            executed = action + noise_rng.normal(0.0, action_noise, size=2).astype(np.float32)
        obs, _, done, step_info = env.step(executed)
        rec.success = step_info["success"]
        rec.clip_count = step_info["clip_count"]
    rec.steps = env.step_count
    rec.final_frame = obs.rgb if record else None
    return rec
