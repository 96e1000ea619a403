"""Run scripted experts on Panda tasks and chains (the `lcb sim oracle --robot panda` core)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bridge.panda.env import PandaEnv
from sim_bridge.panda.experts import make_expert

NOISE_MIN_INPUT = 0.2  # |motion input| from which DART noise is added (0.2 = 4 mm or 0.01 rad per step)


@dataclass
class PandaEpisodeRecord:
    """One expert subtask; the per-step lists are filled only when recording."""

    family: str  # task name
    seed: int
    instruction: str
    success: bool = False
    steps: int = 0
    clip_count: int = 0
    action_noise: float = 0.0  # std of the DART noise the env executed on top of the expert (play_expert)
    static: list = field(default_factory=list)  # (200, 200, 3) uint8 per step, the frame each action answered
    gripper: list = field(default_factory=list)  # (84, 84, 3) uint8 per step
    proprio: list = field(default_factory=list)  # (15,) float32 per step
    target: list = field(default_factory=list)  # (6,) float32 commanded TCP target per step (obs.target)
    waypoints: list = field(default_factory=list)  # (4,) float32 expert's phase goal per step (Expert.waypoint)
    actions: list = field(default_factory=list)  # (7,) float32 per step
    stages: list = field(default_factory=list)  # stage of the observation each action answered


def play_expert(env: PandaEnv, obs, record: PandaEpisodeRecord | None = None, action_noise: float = 0.0,
                rng: np.random.Generator | None = None) -> tuple[bool, int, object]:
    """Run the current subtask's expert to success or the step limit; (success, steps, last obs).

    action_noise > 0 (DART): Gaussian noise of that std is added to the six motion inputs the env
    executes while the expert moves faster than NOISE_MIN_INPUT, and the record keeps the expert's
    clean action. The expert steers its target back, so the data shows recoveries from the small
    errors a policy makes. The last small steps onto a waypoint, grips and settles stay clean: the
    expert ends a move only on the exact waypoint, and a shaken grasp teaches nothing but drops."""
    if not (action_noise >= 0.0 and np.isfinite(action_noise)):
        raise ValueError(f"action_noise must be a finite value >= 0, got {action_noise!r}")
    if action_noise > 0 and rng is None:
        raise ValueError("action_noise > 0 needs a seeded rng (np.random.default_rng(seed))")
    expert = make_expert(env.task.name)
    expert.reset(env)
    done, info = False, {"success": False, "step": 0, "clip_count": 0}
    while not done:
        action = expert.act(env).astype(np.float32)
        if record is not None:
            record.static.append(obs.rgb_static)
            record.gripper.append(obs.rgb_gripper)
            record.proprio.append(obs.proprio)
            record.target.append(obs.target)
            record.waypoints.append(expert.waypoint(env))
            record.actions.append(action)
            record.stages.append(obs.stage)
        executed = action
        if action_noise > 0 and np.abs(action[:6]).max() >= NOISE_MIN_INPUT:
            executed = action.copy()
            executed[:6] = np.clip(action[:6] + rng.normal(0.0, action_noise, 6), -1.0, 1.0)
        obs, _, done, info = env.step(executed)
    if record is not None:
        record.clip_count = info["clip_count"]
        record.action_noise = float(action_noise)
    return bool(info["success"]), int(info["step"]), obs


def run_expert_episode(env: PandaEnv, task: str, seed: int, record: bool = False,
                       action_noise: float = 0.0) -> PandaEpisodeRecord:
    """Reset to a start state where `task` is possible and let its expert act (noise seeded by `seed`)."""
    obs = env.reset(seed=seed, task=task)
    rec = PandaEpisodeRecord(task, seed, env.task_info.instruction)
    rec.success, rec.steps, _ = play_expert(env, obs, rec if record else None, action_noise,
                                            np.random.default_rng(seed) if action_noise > 0 else None)
    return rec


def run_oracle(tasks, episodes: int, seed: int = 0, env: PandaEnv | None = None) -> dict:
    """{task: {episodes, successes, success_rate, mean_steps}} (the pushing oracle's JSON shape)."""
    from sim_bridge.panda.env import PandaEnvConfig

    own = env is None
    env = env or PandaEnv(PandaEnvConfig(render=False))
    results = {}
    for task in tasks:
        recs = [run_expert_episode(env, task, s) for s in range(seed, seed + episodes)]
        k = sum(r.success for r in recs)
        results[task] = {"episodes": episodes, "successes": k, "success_rate": k / episodes,
                         "mean_steps": sum(r.steps for r in recs) / episodes}
    if own:
        env.close()
    return results


def run_expert_chain(env: PandaEnv, seed: int) -> list:
    """Play sampled chain `seed` with the experts: [(task, success), ...], stopping at the first failure."""
    from sim_bridge.panda.chains import sample_chain

    start, chain = sample_chain(seed)
    obs = env.reset(seed=seed, task=chain[0], start=start)
    outcomes = []
    for i, task in enumerate(chain):
        if i:
            obs = env.begin_task(task)
        ok, _, obs = play_expert(env, obs)
        outcomes.append((task, ok))
        if not ok:
            break
    return outcomes
