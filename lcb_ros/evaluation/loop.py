"""The evaluation loop: one episode = env + a conditioner (the method) + the policy, in sim time.

Two rates in-process, deterministically: the conditioner is asked for a new latent every
`replan_every` environment steps (and, with `replan_on_goal`, when the policy says its goal is
reached). In the default asynchronous mode the policy keeps acting on the
previous latent while the planner "thinks", and the new latent reaches it `planner_delay_steps`
steps after the observation it was planned from (a fixed, reproducible stand-in for the planner's
latency; the ROS runtime measures the real one). With `sync=True` the policy waits: the new latent
is used on the very step it was planned for, as in the paper's CALVIN comparison.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

EPISODE_SEED_STRIDE = 100_000  # seeds of different families never collide below this many episodes


@dataclass
class EvalConfig:
    """What is evaluated and how; every field lands in the results JSON."""

    # Task families (sim_bridge.constants.FAMILIES names).
    families: tuple[str, ...] = ()
    # Episodes per family (the benchmark uses 50).
    episodes: int = 50
    # Base seed; episode i of family f uses seed_for(f, i), independent of workers and order.
    seed: int = 0
    # Blocks on the table (the benchmark uses 8).
    num_blocks: int = 8
    # Step limit per episode (the benchmark uses 200; the sort task uses its own budget).
    max_steps: int = 200
    # LLM update period in environment steps (the paper used 40).
    replan_every: int = 40
    # The policy waits for each new latent (True) or keeps acting on the old one (False).
    sync: bool = False
    # Async mode: steps between the planner's observation and its latent reaching the policy.
    planner_delay_steps: int = 1
    # Worker processes (episodes are spread over them; results do not depend on this).
    workers: int = 1
    # "templated" (the simulator's instructions) or "paraphrase" (held-out evaluation phrasings).
    instructions: str = "templated"
    # The LCB planner's reply: "short" (the canned draft "Sure, <ACT>.", no decoding) or "full"
    # (it says the step it will take, then <ACT>; a few hundred ms more per plan on this CPU).
    planner_mode: str = "short"
    # oracle-language reads the ground-truth sub-goal "step" (every step, privileged, the paper's
    # LangTable) or "replan" (at the planner's rate and delay: what a perfect planner would give the
    # policy, so the gap to lcb is the planner's and the gap to "step" is the update period's).
    oracle_rate: str = "step"
    # Also ask the planner on the step after the policy's goal head first sees its block at the
    # goal (ActResult.goal_reached turning true; the policy's goal_reached_radius must be set), so
    # a finished step is followed by the next one without waiting for the period.
    replan_on_goal: bool = False
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        from sim_bridge import constants as C

        self.families = tuple(self.families) or tuple(C.LT5)
        for fam in self.families:
            if fam not in C.FAMILIES:
                raise ValueError(f"unknown family {fam!r}; valid: {', '.join(C.FAMILIES)}")
        for name in ("episodes", "max_steps", "replan_every", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.planner_delay_steps < 0:
            raise ValueError(f"planner_delay_steps must be >= 0, got {self.planner_delay_steps}")
        if self.instructions not in ("templated", "paraphrase"):
            raise ValueError(f"instructions must be 'templated' or 'paraphrase', got {self.instructions!r}")
        if self.planner_mode not in ("short", "full"):
            raise ValueError(f"planner_mode must be 'short' or 'full', got {self.planner_mode!r}")
        if self.oracle_rate not in ("step", "replan"):
            raise ValueError(f"oracle_rate must be 'step' or 'replan', got {self.oracle_rate!r}")

    def seed_for(self, family: str, index: int) -> int:
        from sim_bridge import constants as C

        return self.seed * EPISODE_SEED_STRIDE * len(C.FAMILIES) + C.FAMILIES.index(family) * EPISODE_SEED_STRIDE + index


@dataclass
class EpisodeOutcome:
    family: str
    seed: int
    instruction: str
    success: bool
    steps: int
    held_steps: int
    plans: int
    planner_texts: list[str]
    subgoals_done: int  # of the task's sub-goals, how many hold at the end (sort: blocks placed)
    subgoals: int
    # One row per plan: [step, sub-goals holding when it was asked, index into planner_texts or -1]
    # (a failed long-horizon episode shows where it stalled, and what the planner said there).
    plan_trace: list[list[int]]
    blocks_stranded: int  # blocks the task needs left beyond the effector's reach at the end (Task.stranded_blocks)

    def to_json(self) -> dict:
        return dict(self.__dict__)


def run_episode(env, conditioner, runner, family: str, seed: int, cfg: EvalConfig,
                instruction_override: str | None = None) -> EpisodeOutcome:
    """Run one episode to success or its step budget; returns what happened."""
    obs = env.reset(seed=seed, family=family)
    request = instruction_override or env.task_info.instruction
    conditioner.reset(env.task_info, request, env.describe_scene())
    runner.reset()
    from sim_bridge.constants import CONTROL_HZ

    control_dt = 1.0 / CONTROL_HZ
    latent, latent_step = None, 0
    pending: list[tuple[int, int, object]] = []  # (ready_step, planned_step, latent)
    held = plans = 0
    texts: list[str] = []
    trace: list[list[int]] = []
    success, steps, info = False, 0, {}
    reached = ask = False   # the policy's goal_reached at the last step; ask the planner now
    for t in range(env.max_steps):
        if conditioner.every_step or t % cfg.replan_every == 0 or ask:
            plan = conditioner.plan(obs, request)
            plans += 1
            if plan.text and (not texts or texts[-1] != plan.text):
                texts.append(plan.text)
            if not conditioner.every_step:   # a privileged every-step oracle has no plans to trace
                trace.append([t, env.task.subgoals_done(env.state()), len(texts) - 1 if plan.text else -1])
            delay = 0 if (cfg.sync or conditioner.every_step) else cfg.planner_delay_steps
            pending.append((t + delay, t, plan.latent))
        while pending and pending[0][0] <= t:
            _, latent_step, latent = pending.pop(0)
        age = (t - latent_step) * control_dt if latent is not None else None
        result = runner.act(obs, latent, age)
        held += int(result.held)
        ask = cfg.replan_on_goal and result.goal_reached and not reached   # its rising edge only
        reached = result.goal_reached
        obs, _, done, info = env.step(result.action)
        steps += 1
        success = bool(info.get("success", False))
        if done or success:
            break
    return EpisodeOutcome(family, seed, request, success, steps, held, plans, texts,
                          env.task.subgoals_done(env.state()), len(env.task_info.low_level_instructions),
                          trace, len(env.task.stranded_blocks(env.state())))


def episode_specs(cfg: EvalConfig) -> list[tuple[str, int]]:
    return [(f, cfg.seed_for(f, i)) for f in cfg.families for i in range(cfg.episodes)]


def chunk(specs: list, workers: int) -> list[list]:
    """Contiguous, near-equal chunks, one per worker."""
    size = math.ceil(len(specs) / workers)
    return [specs[i:i + size] for i in range(0, len(specs), size)]
