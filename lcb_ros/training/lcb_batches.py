"""Training batches for the planner: demonstration steps -> (conversation tokens, image, policy batch,
CLIP target), with replay samples mixed in.

One sampler serves both trainers: `interface="act"` (LCB: replies carry <ACT>) and
`interface="language"` (the baseline: the reply is the low-level instruction as text).
Sampling is a pure function of (seed, step, rank), so a resumed run sees the same batches.
"""
from __future__ import annotations

import random

import numpy as np
import torch

from lcb_ros.chat_data import (LONG_HORIZON_FAMILIES, ChatDataConfig, ChatSample, episode_step_sample,
                                replay_sample)
from lcb_ros.image_ops import resize_rgb
from lcb_ros.planner.prompting import pad_batch, training_example
from lcb_ros.planner.tokens import ACT_TOKEN

STOP_REPLY = "The task is complete."
STOP_PROB = 0.1   # share of long-horizon rows taken at the episode's last (task complete) step


def as_language_sample(sample: ChatSample) -> ChatSample:
    """The baseline's version of a sample: the reply is the low-level instruction itself."""
    if sample.form == "replay":
        return sample
    reply = STOP_REPLY if sample.target is None else sample.target + "."
    conversation = sample.conversation[:-1] + [{"role": "assistant", "content": reply}]
    return ChatSample(conversation, "full", sample.form, sample.target, sample.meta)


class PlannerBatchSampler:
    def __init__(self, step_datasets, tokenizer, planner_config, chat_config: ChatDataConfig,
                 replay: dict, replay_prob: float, seed: int, rank: int = 0):
        """replay: {mode: {prompt: answer}} from planner.replay.cached_answers."""
        if not step_datasets:
            raise ValueError("no step datasets given")
        if not 0.0 <= replay_prob < 1.0:
            raise ValueError(f"replay_prob must be in [0, 1), got {replay_prob!r}")
        if replay_prob > 0 and not any(replay.values()):
            raise ValueError("replay_prob > 0 but no replay answers were given")
        self.parts = list(step_datasets)
        self.episodes = [[ds.episodes[i] for i in ds.episode_ids] for ds in self.parts]
        self.sizes = np.array([len(ds) for ds in self.parts])
        self.tokenizer, self.config, self.chat_config = tokenizer, planner_config, chat_config
        self.replay = {m: sorted(a.items()) for m, a in replay.items() if a}
        # rows per family: families are sampled uniformly (long-horizon episodes are ~10x longer
        # and would otherwise dominate every batch)
        self.family_rows = []
        for ds, eps in zip(self.parts, self.episodes):
            fam = np.array([eps[j].family for j in ds.index[:, 0]])
            self.family_rows.append({f: np.flatnonzero(fam == f) for f in sorted(set(fam))})
        self.replay_prob, self.seed, self.rank = replay_prob, seed, rank

    def _rng(self, step: int) -> random.Random:
        return random.Random(f"{self.seed}:{self.rank}:{step}")

    def sample(self, step: int, batch_size: int) -> dict:
        rng = self._rng(step)
        part = rng.choices(range(len(self.parts)), weights=self.sizes.tolist())[0]
        ds = self.parts[part]
        families = self.family_rows[part]
        rows = []
        for _ in range(batch_size):
            fam_rows = families[rng.choice(sorted(families))]
            row = int(fam_rows[rng.randrange(len(fam_rows))])
            local = ds.index[row, 0]
            if self.episodes[part][local].family in LONG_HORIZON_FAMILIES and rng.random() < STOP_PROB:
                row = int(fam_rows[np.searchsorted(ds.index[fam_rows, 0], local, side="right") - 1])  # last step
            rows.append(row)
        rows = np.array(rows)
        policy_batch = ds.get_batch(rows)
        samples = []
        for r in rows:
            local, t = ds.index[r]
            if self.replay and rng.random() < self.replay_prob:
                mode = rng.choice(sorted(self.replay))
                prompt, answer = rng.choice(self.replay[mode])
                sample = replay_sample(prompt, answer, mode)
            else:
                sample = episode_step_sample(self.episodes[part][local], int(t), rng, self.chat_config)
            if self.config.interface == "language":
                sample = as_language_sample(sample)
            samples.append(sample)
        return self.collate(samples, policy_batch)

    def collate(self, samples: list[ChatSample], policy_batch: dict) -> dict:
        cfg = self.config
        examples = [training_example(self.tokenizer, cfg.system_prompt(s.mode), s.conversation,
                                     cfg.num_image_tokens, cfg.max_prompt_tokens) for s in samples]
        batch = pad_batch(examples, self.tokenizer.pad_token_id)
        rgb = policy_batch["rgb"].numpy()                                     # (B, h, w, 3) uint8
        frames = np.stack([resize_rgb(f, cfg.image_width, cfg.image_height) for f in rgb])
        batch["images"] = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0  # (B, 3, H, W)
        # rows whose reply acts on the demonstrated step: policy and CLIP terms apply to these
        acts = [s.target is not None and ACT_TOKEN in s.conversation[-1]["content"] for s in samples]
        batch["acts"] = torch.tensor(acts)                                    # (B,)
        names = {}
        batch["target_ids"] = torch.tensor([names.setdefault(s.target, len(names)) for s in samples])  # (B,)
        batch["policy"] = policy_batch          # its "latent" is g_txt (text embedding of the step)
        batch["forms"] = [s.form for s in samples]
        return batch
