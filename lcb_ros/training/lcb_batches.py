"""Training batches for the planner: demonstration steps -> (conversation tokens, image, policy batch,
CLIP target), with replay samples mixed in.

One sampler serves both trainers: `interface="act"` (LCB: replies carry <ACT>) and
`interface="language"` (the baseline: the reply is the low-level instruction as text), and both
robots: a `RobotLayout` (`layout_for("pushing" | "panda")`) names the policy class, the step data,
the chat forms and the policy's batch fields; the batch's `rgb` is always the planner's camera.
Sampling is a pure function of (seed, step, rank), so a resumed run sees the same batches.
"""
from __future__ import annotations

import dataclasses
import random
from functools import partial
from pathlib import Path

import numpy as np
import torch

from lcb_ros.chat_data import (LONG_HORIZON_FAMILIES, ChatDataConfig, ChatSample, episode_step_sample,
                               partner_question_sample, replay_sample, scene_question_sample)
from lcb_ros.image_ops import resize_rgb
from lcb_ros.planner.prompting import PromptTooLong, pad_batch, training_example
from lcb_ros.planner.tokens import ACT_TOKEN

STOP_REPLY = "The task is complete."
STOP_PROB = 0.1   # share of long-horizon rows taken at the episode's last (task complete) step
# blocks_target: with it the policy term includes the block-slot choice's cross-entropy, the one
# place role ("the blue cube to the green star", not the reverse) reaches z_ACT directly.
POLICY_KEYS = ("rgb", "effector_xy", "effector_target_xy", "effector_history", "action", "latent",
               "aux_target", "blocks_target", "anchor_rgb", "anchor_effector_xy", "anchor_effector_target_xy",
               "anchor_effector_history")
PANDA_POLICY_KEYS = ("rgb_static", "rgb_gripper", "proprio", "target", "waypoint", "action", "latent")


def pushing_step_sample(episode, t: int, rng: random.Random, config: ChatDataConfig) -> tuple[ChatSample, int]:
    """chat_data's conversation for step t, on that same step."""
    return episode_step_sample(episode, t, rng, config), t


def as_language_sample(sample: ChatSample) -> ChatSample:
    """The baseline's version of a sample: the reply is the low-level instruction itself. Chat (a
    reply without `<ACT>`: replay, the scene and partner questions) is kept as is."""
    if ACT_TOKEN not in sample.conversation[-1]["content"] and not sample.form.startswith("long_horizon"):
        return sample
    reply = STOP_REPLY if sample.target is None else sample.target + "."
    conversation = sample.conversation[:-1] + [{"role": "assistant", "content": reply}]
    return ChatSample(conversation, "full", sample.form, sample.target, sample.meta)


class PlannerBatchSampler:
    def __init__(self, step_datasets, tokenizer, planner_config, chat_config: ChatDataConfig,
                 replay: dict, replay_prob: float, seed: int, rank: int = 0, step_sample=pushing_step_sample,
                 image_texts=None):
        """replay: {mode: {prompt: answer}} from planner.replay.cached_answers. step_sample(episode, t,
        rng, chat_config) -> (ChatSample, t'): the conversation for a drawn step, acting on step t' of
        the same episode (RobotLayout.step_sample). image_texts(images (B, 3, H, W)) -> the prompt text
        for each image (LCBPlanner.image_texts); default: the config's fixed image placeholder."""
        if not step_datasets:
            raise ValueError("no step datasets given")
        if not 0.0 <= replay_prob < 1.0:
            raise ValueError(f"replay_prob must be in [0, 1), got {replay_prob!r}")
        if replay_prob > 0 and not any(replay.values()):
            raise ValueError("replay_prob > 0 but no replay answers were given")
        self.parts = list(step_datasets)
        self.episodes = [[ds.episodes[i] for i in ds.episode_ids] for ds in self.parts]
        self.sizes = np.array([len(ds) for ds in self.parts])
        if planner_config.interface == "language" and chat_config.short_prob:
            # The baseline always answers with its step as text, and its inference always carries
            # the previous step: no sample may drop it, as short-mode LCB samples do (chat_data).
            chat_config = dataclasses.replace(chat_config, short_prob=0.0)
        self.tokenizer, self.config, self.chat_config = tokenizer, planner_config, chat_config
        self.replay = {m: sorted(a.items()) for m, a in replay.items() if a}
        # rows per family: families are sampled uniformly (long-horizon episodes are ~10x longer
        # and would otherwise dominate every batch)
        self.family_rows = []
        for ds, eps in zip(self.parts, self.episodes):
            fam = np.array([eps[j].family for j in ds.index[:, 0]])
            self.family_rows.append({f: np.flatnonzero(fam == f) for f in sorted(set(fam))})
        self.replay_prob, self.seed, self.rank, self.step_sample = replay_prob, seed, rank, step_sample
        self.image_texts = image_texts or (lambda images, partner_rng=None: [planner_config.image_placeholder] * len(images))
        if chat_config.shuffle_partners and not getattr(planner_config, "scene_partners", False):
            raise ValueError("shuffle_partners needs a planner with scene_partners (it orders their names), got "
                             f"scene_partners={getattr(planner_config, 'scene_partners', None)!r}")
        # Token counts of the rows dropped for exceeding max_prompt_tokens. Prompt options (scene
        # text, block pairs, partners, a re-plan's previous step) make a rare row longer than the
        # limit; one such row must not end a run, but the count is logged so it is never silent.
        self.too_long: list[int] = []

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
        samples, board_questions = [], {}
        chat = self.chat_config
        for i, r in enumerate(rows):
            local, t = ds.index[r]
            if chat.scene_question_prob and rng.random() < chat.scene_question_prob:
                board_questions[i] = partial(scene_question_sample, form=chat.first_hop_form)   # from this row's board
                samples.append(None)
                continue
            if chat.partner_question_prob and rng.random() < chat.partner_question_prob:
                board_questions[i] = partner_question_sample   # from the names of the blocks on this row's board
                samples.append(None)
                continue
            if self.replay and rng.random() < self.replay_prob:
                mode = rng.choice(sorted(self.replay))
                prompt, answer = rng.choice(self.replay[mode])
                sample = replay_sample(prompt, answer, mode)
            else:
                sample, t_act = self.step_sample(self.episodes[part][local], int(t), rng, self.chat_config)
                rows[i] = r - t + t_act   # an episode's steps are consecutive rows
            if self.config.interface == "language":
                sample = as_language_sample(sample)
            samples.append(sample)
        policy_batch = ds.get_batch(rows)
        for i, make in board_questions.items():
            samples[i] = self._board_question(policy_batch, i, rng, make) or \
                self.step_sample(self.episodes[part][ds.index[rows[i], 0]], int(ds.index[rows[i], 1]), rng,
                                 self.chat_config)[0]
            if self.config.interface == "language":
                samples[i] = as_language_sample(samples[i])
        return self.collate(samples, policy_batch, rng)

    @staticmethod
    def _board_question(policy_batch: dict, i: int, rng: random.Random, make):
        """make(blocks {name: (x, y)} on row i's board, rng): a question about that board, or None."""
        from sim_bridge.constants import BLOCKS_8

        if "blocks_target" not in policy_batch:
            raise ValueError("scene_question_prob and partner_question_prob > 0 need block positions in the "
                             "batch (pushing data)")
        xy = policy_batch["blocks_target"][i].numpy()                          # (8, 2) metres, NaN = absent
        blocks = {n: (float(x), float(y)) for n, (x, y) in zip(BLOCKS_8, xy) if np.isfinite(x)}
        return make(blocks, rng)

    def collate(self, samples: list[ChatSample], policy_batch: dict, rng: random.Random | None = None) -> dict:
        """rng: the step's generator, which orders the scene text's partners with shuffle_partners."""
        cfg = self.config
        rgb = policy_batch["rgb"].numpy()                                     # (B, h, w, 3) uint8
        frames = np.stack([resize_rgb(f, cfg.image_width, cfg.image_height) for f in rgb])
        images = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 255.0  # (B, 3, H, W)
        examples, keep, dropped = [], [], []
        partner_rng = rng if self.chat_config.shuffle_partners else None
        for i, (s, text) in enumerate(zip(samples, self.image_texts(images, partner_rng))):
            try:
                examples.append(training_example(self.tokenizer, cfg.system_prompt(s.mode), s.conversation, text,
                                                 cfg.max_prompt_tokens))
                keep.append(i)
            except PromptTooLong as err:
                dropped.append(err.n_tokens)
        self.too_long += dropped
        if not examples:
            raise ValueError(f"every row of the batch is longer than max_prompt_tokens={cfg.max_prompt_tokens} "
                             f"({dropped} tokens); raise max_prompt_tokens in the planner config")
        if dropped:   # the batch keeps its other rows, in order
            idx = torch.tensor(keep)
            samples, images = [samples[i] for i in keep], images[idx]
            policy_batch = {k: v[idx] if isinstance(v, torch.Tensor) else v for k, v in policy_batch.items()}
        batch = pad_batch(examples, self.tokenizer.pad_token_id)
        batch["images"] = images
        # rows whose reply acts on the demonstrated step: policy and CLIP terms apply to these
        acts = [s.target is not None and ACT_TOKEN in s.conversation[-1]["content"] for s in samples]
        batch["acts"] = torch.tensor(acts)                                    # (B,)
        names = {}
        batch["target_ids"] = torch.tensor([names.setdefault(s.target, len(names)) for s in samples])  # (B,)
        batch["policy"] = policy_batch          # its "latent" is g_txt (text embedding of the step)
        batch["forms"] = [s.form for s in samples]
        batch["modes"] = [s.mode for s in samples]
        return batch


def _policy_frames(rgb: torch.Tensor, config) -> torch.Tensor:
    """Dataset frames (B, h, w, 3) uint8 -> the pushing policy's input size, with the shared resize."""
    if tuple(rgb.shape[1:3]) == (config.image_height, config.image_width):
        return rgb
    frames = [resize_rgb(f, config.image_width, config.image_height) for f in rgb.cpu().numpy()]
    return torch.from_numpy(np.stack(frames)).to(rgb.device) if frames else rgb[:, :config.image_height, :config.image_width]


def once_per_directory(dirs, load) -> list:
    """load(d) for each directory, in order, with a directory given twice loaded once: `--data A A B`
    weights A twice in the sampler (parts are drawn by steps) without two copies of its frames in
    memory (preloaded frames are 43 kB a step: 1.2 GB for the 27,904 steps of the sort set R22-R27 used)."""
    loaded = {}
    for d in dirs:
        key = Path(d).resolve()
        if key not in loaded:
            loaded[key] = load(d)
    return [loaded[Path(d).resolve()] for d in dirs]


class RobotLayout:
    """What `lcb train lcb` does differently per robot; planner, losses and loop are shared."""

    name = "pushing"
    policy_keys = POLICY_KEYS             # batch fields the policy term reads
    planner_defaults: dict = {}           # PlannerConfig values under the user's --planner overrides
    step_sample = staticmethod(pushing_step_sample)

    def default_policy(self):
        from lcb_ros.policy import DEFAULT_CHECKPOINT
        return DEFAULT_CHECKPOINT

    def load_policy(self, directory):
        from lcb_ros.policy import PolicyModel
        return PolicyModel.from_pretrained(directory)

    def step_datasets(self, dirs, policy, encoder) -> list:
        from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
        from sim_bridge.dataset import EpisodeDataset

        history = 0 if policy is None else policy.config.history_length
        cfg = StepDatasetConfig(history_length=history, preload=True,
                                anchors=bool(policy is not None and policy.config.goal_memory))
        return once_per_directory(dirs, lambda d: StepDataset(EpisodeDataset(d), cfg, encoder=encoder))

    def check(self, step_datasets, planner_config) -> None:
        """Raise when the stored frames cannot give the planner what it sees at run time."""

    def policy_inputs(self, pb: dict, policy) -> dict:
        pb["rgb"] = _policy_frames(pb["rgb"], policy.config)
        if "anchor_rgb" in pb:
            pb["anchor_rgb"] = _policy_frames(pb["anchor_rgb"], policy.config)
        return pb


class PandaLayout(RobotLayout):
    """The 7-DoF PandaPolicyModel on PandaStepDataset; the planner sees the static camera, square."""

    name = "panda"
    policy_keys = PANDA_POLICY_KEYS

    def __init__(self):
        from lcb_ros.panda_chat_data import PandaStepChat
        from lcb_ros.training.train_lcb import PANDA_PLANNER_IMAGE

        self.planner_defaults = {"image_width": PANDA_PLANNER_IMAGE, "image_height": PANDA_PLANNER_IMAGE}
        self.step_sample = PandaStepChat()   # one chain pool for the trainer's and the head fit's samplers

    def default_policy(self):
        from lcb_ros.evaluation.chains import PANDA_CHECKPOINT
        return PANDA_CHECKPOINT / "policy"

    def load_policy(self, directory):
        from lcb_ros.policy.configuration_panda_policy import is_panda_checkpoint
        from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel

        if not is_panda_checkpoint(directory):
            raise ValueError(f"robot 'panda' needs a panda policy checkpoint (config.json robot='panda'), got "
                             f"{str(directory)!r}; train one with `lcb train panda-policy`")
        return PandaPolicyModel.from_pretrained(directory)

    def step_datasets(self, dirs, policy, encoder) -> list:
        from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
        from lcb_ros.training.step_dataset import PandaStepDataset
        from sim_bridge.panda.dataset import PandaEpisodeDataset

        c = policy.config if policy is not None else PandaPolicyConfig()   # no policy: its default sizes
        return once_per_directory(dirs, lambda d: PandaStepDataset(PandaEpisodeDataset(d), c.static_size, c.gripper_size,
                                                                   encoder, c.target_input, c.waypoint_head))

    def check(self, step_datasets, planner_config) -> None:
        w, h = planner_config.image_width, planner_config.image_height
        for ds in step_datasets:
            side = ds.image_size[0]
            if side < max(w, h):   # an upsampled frame is not what resize_rgb makes of the 200 px render
                raise ValueError(f"stored static frames of {side} px are smaller than the planner's {w}x{h} "
                                 f"image; pass --planner '{{\"image_width\": {side}, \"image_height\": {side}}}'")

    def policy_inputs(self, pb: dict, policy) -> dict:
        return pb   # PandaStepData already holds the frames at the policy's sizes


def layout_for(robot: str) -> RobotLayout:
    layouts = {"pushing": RobotLayout, "panda": PandaLayout}
    if robot not in layouts:
        raise ValueError(f"robot must be one of {sorted(layouts)}, got {robot!r}")
    return layouts[robot]()
