"""Chat data for the LCB planner on the 7-DoF arm tasks, built with lcb_ros.chat_data's templates.

Forms (`ChatSample.form`):
  question / explain_first  chat_data's forms on a Panda demonstration step: the request wraps the
                            episode's instruction; the target (policy / CLIP) is that instruction
  rephrased                 the request uses *another* training phrasing of the same task, the
                            target stays the demonstration's instruction: z_ACT must not depend on
                            the wording (the evaluation asks with unseen paraphrases)
  long_horizon:<stage>      a CALVIN chain asked for at once ("open the drawer, then lift the red
                            block, then ..."), answered with the current subtask (chat_data's
                            long-horizon answers; `stop` after the last subtask, no <ACT>)
Only training phrasings are used: `phrasings(task, "eval")` stays unseen by every model.

    samples = panda_chat_samples(PandaEpisodeDataset(DIR), n=1000, seed=0)
    write_jsonl(samples, "/tmp/panda_chat.jsonl")

`lcb train lcb --robot panda` draws the same forms one demonstration step at a time
(`PandaStepChat`), so every actionable sample has an observation and an expert action for the
policy term.
"""
from __future__ import annotations

import json
import random
from dataclasses import dataclass
from pathlib import Path

from lcb_ros.chat_data import ChatDataConfig, actionable_sample, episode_step_sample, long_horizon_sample

CHAIN_JOINER = ", then "


@dataclass
class PandaChatConfig:
    """Mix of forms for the arm tasks (the rest are chat_data's question / explain-first forms)."""

    rephrased_prob: float = 0.3  # share of step samples asked with another phrasing of the task
    chain_prob: float = 0.2  # share of samples that are long-horizon chain requests
    chat: ChatDataConfig = None  # chat_data's own mix (explain-first share, short/full share)

    def __post_init__(self):
        self.chat = self.chat or ChatDataConfig()
        for name in ("rephrased_prob", "chain_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if self.rephrased_prob + self.chain_prob > 1.0:
            raise ValueError(f"rephrased_prob + chain_prob must be <= 1, got "
                             f"{self.rephrased_prob} + {self.chain_prob}")


def chain_request(instructions) -> str:
    """'open the drawer, then lift the red block, then ...' (one request for a whole chain)."""
    items = [str(i).strip().rstrip(".") for i in instructions]
    if not items or not all(items):
        raise ValueError(f"a chain request needs non-empty instructions, got {list(instructions)!r}")
    return CHAIN_JOINER.join(items)


def rephrased_sample(episode, t: int, rng: random.Random, config: ChatDataConfig):
    from sim_bridge.panda.phrasings import phrasings

    low = episode.low_level_instructions[t]
    others = [p for p in phrasings(episode.family, "train") if p != low] or [low]
    sample = actionable_sample(rng.choice(others), low, rng, config)
    sample.form = "rephrased" if sample.form == "question" else sample.form
    return sample


def chain_stage_sample(steps, k: int, rng: random.Random, config: ChatDataConfig):
    """Stage k of the chain request made of `steps` (one phrasing per subtask): 0 = start, 1 ..
    len - 1 = transition (the previous subtask as context), len(steps) = stop after the last."""
    request = chain_request(steps)
    if k == len(steps):
        return long_horizon_sample(request, steps[-1], "stop", steps[-1], rng, config)
    return long_horizon_sample(request, steps[k], "transition" if k else "start", steps[k - 1] if k else None,
                               rng, config)


def chain_samples(chain_seed: int, rng: random.Random, config: ChatDataConfig) -> list:
    """One sample per stage of chain `chain_seed`: start, a transition per later subtask, stop."""
    from sim_bridge.panda.chains import sample_chain
    from sim_bridge.panda.phrasings import phrasings

    _, tasks = sample_chain(chain_seed)
    steps = [rng.choice(phrasings(t, "train")) for t in tasks]
    out = [chain_stage_sample(steps, k, rng, config) for k in range(len(steps) + 1)]
    for s in out:
        s.meta.update({"chain_seed": chain_seed, "tasks": tasks})
    return out


class PandaStepChat:
    """The forms of `panda_chat_samples`, drawn for one sampled demonstration step.

    `step_chat(episode, t, rng, chat_config) -> (sample, t')` (PlannerBatchSampler's `step_sample`);
    `chat_config` (the trainer's explain-first / short shares) replaces `config.chat`. The trainer
    picks the step (tasks uniformly); this picks the form, and the target is always the step's own
    instruction, so z_ACT is trained against the latent the policy saw with that observation. A
    long-horizon row places the step's task where it occurs in one of `pool` chains (seeds from
    `chain_seed_base`, away from the evaluation's), phrased as the demonstration, and moves to the
    frame its stage describes: the subtask's first (start / transition) or the episode's last (stop).
    """

    def __init__(self, config: PandaChatConfig | None = None, chain_seed_base: int = 500_000, pool: int = 1000):
        if not isinstance(pool, int) or pool < 1:
            raise ValueError(f"pool must be a positive int, got {pool!r}")
        self.config, self.chain_seed_base, self.pool_size = config or PandaChatConfig(), chain_seed_base, pool
        self._pool = None

    def pool(self) -> dict:
        """{task: [(chain tasks, k), ...]}; k == len(chain) is the stop after the chain's last task."""
        if self._pool is None:   # ≈ 1 ms per chain, so built once and on first use
            from sim_bridge.panda.chains import sample_chain

            self._pool = {}
            for seed in range(self.chain_seed_base, self.chain_seed_base + self.pool_size):
                tasks = tuple(sample_chain(seed)[1])
                for k in range(len(tasks) + 1):
                    self._pool.setdefault(tasks[min(k, len(tasks) - 1)], []).append((tasks, k))
        return self._pool

    def __call__(self, episode, t: int, rng: random.Random, chat_config: ChatDataConfig):
        from sim_bridge.panda.phrasings import phrasings

        c = self.config
        u = rng.random()
        entries = self.pool().get(episode.family) if u < c.chain_prob else None
        if entries:
            tasks, k = rng.choice(entries)
            t = len(episode.low_level_instructions) - 1 if k == len(tasks) else 0
            steps = [rng.choice(phrasings(name, "train")) for name in tasks]
            steps[min(k, len(tasks) - 1)] = episode.low_level_instructions[t]
            sample = chain_stage_sample(steps, k, rng, chat_config)
            sample.meta.update({"tasks": list(tasks), "k": k})
        elif u < c.chain_prob + c.rephrased_prob:
            sample = rephrased_sample(episode, t, rng, chat_config)
        else:
            sample = episode_step_sample(episode, t, rng, chat_config)
        sample.meta.update({"task": episode.family, "seed": episode.seed, "t": t})
        return sample, t


def panda_chat_samples(episodes, n: int, seed: int = 0, config: PandaChatConfig | None = None,
                       chain_seed_base: int = 500_000) -> list:
    """`n` samples from Panda demonstrations (anything indexable of PandaEpisode) and sampled chains.

    Chain seeds start at `chain_seed_base`, away from the evaluation's chains (seeds 0, 1, ...).
    """
    config = config or PandaChatConfig()
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive int, got {n!r}")
    if len(episodes) == 0:
        raise ValueError("no Panda episodes to build chat samples from")
    rng = random.Random(seed)
    out: list = []
    chain_seed = chain_seed_base
    while len(out) < n:
        u = rng.random()
        if u < config.chain_prob:
            out += chain_samples(chain_seed, rng, config.chat)
            chain_seed += 1
            continue
        episode = episodes[rng.randrange(len(episodes))]
        t = rng.randrange(len(episode.low_level_instructions))
        if u < config.chain_prob + config.rephrased_prob:
            sample = rephrased_sample(episode, t, rng, config.chat)
        else:
            sample = episode_step_sample(episode, t, rng, config.chat)
        sample.meta.update({"task": episode.family, "seed": episode.seed, "t": t})
        out.append(sample)
    return out[:n]


def write_jsonl(samples, path) -> Path:
    """One JSON object per line: conversation, mode, form, target, meta."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as f:
        for s in samples:
            f.write(json.dumps({"conversation": s.conversation, "mode": s.mode, "form": s.form,
                                "target": s.target, "meta": s.meta}) + "\n")
    return path
