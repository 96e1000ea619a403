"""In-process evaluation of the oracle-language policy: ground-truth instruction -> TextEncoder -> policy.

The episode loop is `lcb eval`'s (lcb_ros.evaluation.loop) with the oracle-language method, so
a number seen during training and one from `lcb eval --methods oracle-language` mean the same
thing; this module only keeps the training-time bookkeeping (seeds start at `seed`, one env). The
latent is the text embedding of the current low-level instruction (the "policy alone" row of the
paper's Table I). Evaluation seeds start at `seed` and never overlap the demonstration seeds when
`seed` is chosen above them (the default 10**6 is).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class PolicyEvalConfig:
    """What is evaluated and how."""

    # Task families (sim_bridge.constants names); default = the paper's five (LT5).
    families: tuple[str, ...] = ()
    # Episodes per family (the benchmark uses 50).
    episodes: int = 50
    # Seed of the first episode; episode i of every family uses seed + i.
    seed: int = 1_000_000
    # Blocks on the table (the benchmark uses 8).
    num_blocks: int = 8
    # Step limit per episode (the benchmark uses 200).
    max_steps: int = 200
    # Print one line per episode.
    verbose: bool = False
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        from sim_bridge import constants as C

        self.families = tuple(self.families) or tuple(C.LT5)
        for fam in self.families:
            if fam not in C.FAMILIES:
                raise ValueError(f"unknown family {fam!r}; valid: {', '.join(C.FAMILIES)}")
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")


def run_episode(env, runner, encoder, seed: int, family: str) -> dict:
    """One oracle-language episode through the shared evaluation loop (lcb_ros.evaluation.loop)."""
    from lcb_ros.evaluation.conditioners import OracleLanguage
    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.evaluation.loop import run_episode as run_shared

    cfg = EvalConfig(families=(family,), episodes=1, max_steps=env.config.max_steps)
    out = run_shared(env, OracleLanguage(encoder), runner, family, seed, cfg)
    return {"seed": seed, "family": family, "instruction": out.instruction, "success": out.success,
            "steps": out.steps, "held": out.held_steps}


def evaluate_policy(runner, encoder, config: PolicyEvalConfig | None = None) -> dict:
    """Success per family and the mean over families: {"per_family": {...}, "mean_success": x, ...}."""
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    config = config or PolicyEvalConfig()
    env = PushingEnv(PushingEnvConfig(num_blocks=config.num_blocks, max_steps=config.max_steps))
    t0 = time.perf_counter()
    per_family, episodes = {}, []
    try:
        for fam in config.families:
            wins = 0
            for i in range(config.episodes):
                ep = run_episode(env, runner, encoder, config.seed + i, fam)
                wins += ep["success"]
                episodes.append(ep)
                if config.verbose:
                    print(f"  {fam} seed={ep['seed']} success={ep['success']} steps={ep['steps']}", flush=True)
            per_family[fam] = wins / config.episodes
    finally:
        env.close()
    return {"per_family": per_family, "mean_success": float(np.mean(list(per_family.values()))),
            "episodes_per_family": config.episodes, "seed": config.seed, "num_blocks": config.num_blocks,
            "max_steps": config.max_steps, "seconds": round(time.perf_counter() - t0, 1),
            "episodes": episodes}
