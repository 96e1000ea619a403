"""In-process demonstration collection for policy training: DART noise and DAgger relabelling.

Plain behaviour cloning on clean expert trajectories only ever sees states on the expert's path;
a policy that drifts a few millimetres meets states it never saw. Two standard remedies, both cheap
here because the scripted expert reads the simulator state and can label any state:
- DART: execute expert action + Gaussian noise, store the clean expert action as the label;
- DAgger: execute the *policy's* action (PolicyRunner on the ground-truth instruction), store the
  expert's action for the visited state.
Episodes are kept in memory with the fields of sim_bridge.dataset.Episode, so StepDataset reads
them like an on-disk EpisodeDataset. Frames go through lcb_ros.image_ops.resize_rgb from the
320x180 camera, exactly as the dataset writer and the runner do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcb_ros.image_ops import resize_rgb
from sim_bridge.experts import goal_points


@dataclass
class CollectConfig:
    """What to collect."""

    families: tuple[str, ...] = ()  # default: the paper's five (LT5)
    episodes_per_family: int = 100  # episodes of each family
    seed: int = 0  # episode i of a family uses seed + i (keep below the evaluation seeds)
    noise_std: float = 0.0  # DART: std (m) of Gaussian noise added to the executed action
    noise_fraction: float = 0.5  # fraction of episodes that get the noise
    image_width: int = 160  # stored frame width
    image_height: int = 90  # stored frame height
    num_blocks: int = 8  # blocks on the table
    max_steps: int = 200  # step limit
    expert_routes: str = "named"  # the expert's route planning (sim_bridge.experts.ROUTES)

    def __post_init__(self):
        from sim_bridge import constants as C

        self.families = tuple(self.families) or tuple(C.LT5)
        for fam in self.families:
            if fam not in C.FAMILIES:
                raise ValueError(f"unknown family {fam!r}; valid: {', '.join(C.FAMILIES)}")
        if self.episodes_per_family < 1:
            raise ValueError(f"episodes_per_family must be >= 1, got {self.episodes_per_family}")
        if self.noise_std < 0 or not 0 <= self.noise_fraction <= 1:
            raise ValueError(f"need noise_std >= 0 and noise_fraction in [0, 1], got "
                             f"{self.noise_std!r}, {self.noise_fraction!r}")


@dataclass
class MemoryEpisode:
    """One episode in RAM, with the fields StepDataset reads (as sim_bridge.dataset.Episode)."""

    rgb: np.ndarray  # (T, h, w, 3) uint8
    actions: np.ndarray  # (T, 2) float32 expert labels
    effector_xy: np.ndarray  # (T, 2) float32
    effector_target_xy: np.ndarray  # (T, 2) float32
    instruction: str
    low_level_instructions: list
    stages: list
    family: str
    seed: int
    success: bool
    # Every action is the expert's label for the visited state, so the steps are valid training
    # data even when the executing (noisy or learner) policy failed: StepDataset keeps them.
    expert_labelled: bool = True
    goal_xy: np.ndarray | None = None  # (T, 4) float32: moved block xy + its goal xy (expert's)
    blocks_xy: np.ndarray | None = None  # (T, 8, 2) float32: every block (sim_bridge BLOCKS_8 order)


def collect_episode(env, expert, seed, family, cfg: CollectConfig, rng, runner=None, encoder=None,
                    noisy=False) -> MemoryEpisode:
    obs = env.reset(seed=seed, family=family)
    expert.reset(env)
    if runner is not None:
        runner.reset()
    frames, acts, ees, tgts, goals, slots, instr, stages = [], [], [], [], [], [], [], []
    latent, current = None, None
    success = False
    for _ in range(env.max_steps):
        label = np.asarray(expert.act(env), np.float32)
        goals.append(goal_points(expert, env))
        slots.append(env.block_slots())
        frames.append(resize_rgb(obs.rgb, cfg.image_width, cfg.image_height))
        acts.append(label)
        ees.append(np.asarray(obs.effector_xy, np.float32))
        tgts.append(np.asarray(obs.effector_target_xy, np.float32))
        instr.append(obs.low_level_instruction)
        stages.append(obs.stage)
        executed = label
        if runner is not None:
            if obs.low_level_instruction != current:
                current = obs.low_level_instruction
                latent = encoder.encode_one(current)
            executed = runner.act(obs, latent, 0.0).action
        elif noisy:
            executed = label + rng.normal(0.0, cfg.noise_std, size=2).astype(np.float32)
        obs, _, done, info = env.step(np.clip(executed, -0.1, 0.1))
        success = bool(info["success"])
        if done or success:
            break
    return MemoryEpisode(np.stack(frames), np.stack(acts), np.stack(ees), np.stack(tgts),
                         env.task_info.instruction, instr, stages, family, seed, success,
                         goal_xy=np.stack(goals), blocks_xy=np.stack(slots))


def collect(cfg: CollectConfig, runner=None, encoder=None, progress: bool = True) -> list[MemoryEpisode]:
    """Expert (optionally DART-noised) or DAgger (runner given) episodes for every family."""
    from tqdm import tqdm

    from sim_bridge.experts import make_expert
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    if runner is not None and encoder is None:
        raise ValueError("DAgger collection needs the text encoder to embed instructions, got encoder=None")
    env = PushingEnv(PushingEnvConfig(num_blocks=cfg.num_blocks, max_steps=cfg.max_steps))
    rng = np.random.default_rng(cfg.seed)
    episodes = []
    jobs = [(fam, cfg.seed + i) for fam in cfg.families for i in range(cfg.episodes_per_family)]
    try:
        for fam, seed in tqdm(jobs, desc="collect", disable=not progress, mininterval=5):
            noisy = cfg.noise_std > 0 and rng.random() < cfg.noise_fraction
            episodes.append(collect_episode(env, make_expert(fam, cfg.expert_routes), seed, fam, cfg, rng,
                                            runner, encoder, noisy))
    finally:
        env.close()
    return episodes
