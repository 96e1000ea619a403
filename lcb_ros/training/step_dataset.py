"""StepDataset: random access to single steps of demonstration episodes, as policy batches.

Wraps `sim_bridge.dataset.EpisodeDataset` (one directory per episode; frames read on access). Each
item is one time step t of one episode in the layout `PolicyModel` expects (see
lcb_ros/policy/modeling_policy.py), plus the text of the current low-level instruction, so both
the policy trainer (latent = its text embedding) and the LCB trainer (latent = z_ACT from the
planner, CLIP target = the same embedding) can use it.

    steps = StepDataset(EpisodeDataset(dir), history_length=4, encoder=TextEncoder.load())
    item = steps[i]   # rgb (H,W,3) uint8, effector_xy (2,), effector_target_xy (2,),
                      # effector_history (k,2), action (2,), latent (384,) if an encoder was given,
                      # aux_target (4,) if every episode has goal_xy (NaN rows = no goal),
                      # blocks_target (8, 2) if every episode has blocks_xy (NaN = absent block),
                      # instruction str, episode int, t int
    loader = torch.utils.data.DataLoader(steps, batch_size=64, shuffle=True)  # default collate works

`preload=True` copies every frame into one uint8 tensor (≈43 kB per 160x90 step) so that
`get_batch(indices)` is a single gather: the fast path for CPU training.

`PandaStepDataset` is the same interface over Panda episodes (the 7-DoF policy's batch layout), for
the planner trainer.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass
class StepDatasetConfig:
    """Which steps are used and what each item carries."""

    # Past effector positions per item (t-1 .. t-k, the first position repeated before t = k).
    history_length: int = 4
    # Keep only episodes whose expert succeeded (failed demonstrations teach failure); episodes
    # flagged expert_labelled (DART / DAgger, relabelled by the expert) are always kept.
    only_successful: bool = True
    # Restrict to these families (None = all in the directory).
    families: tuple[str, ...] | None = None
    # Copy all frames into RAM (fast batches); False reads each frame from disk per item.
    preload: bool = False
    # Also return the inputs of each step's anchor -- the first step of its episode under the same
    # instruction -- as anchor_rgb, anchor_effector_xy, ... (for policies with goal memory).
    anchors: bool = False

    def __post_init__(self):
        if self.history_length < 0:
            raise ValueError(f"history_length must be >= 0, got {self.history_length}")
        if self.families is not None:
            self.families = tuple(self.families)
            if not self.families:
                raise ValueError(f"families must be None or non-empty, got {self.families!r}")


class StepDataset(torch.utils.data.Dataset):
    """Steps of an EpisodeDataset as dicts of tensors (see module doc)."""

    def __init__(self, episodes, config: StepDatasetConfig | None = None, encoder=None, **overrides):
        self.config = config or StepDatasetConfig(**overrides)
        if config is not None and overrides:
            raise ValueError(f"pass either config or keyword overrides, not both: {sorted(overrides)}")
        self.episodes = episodes
        keep = []
        for i in range(len(episodes)):
            ep = episodes[i]
            if self.config.only_successful and not (ep.success or getattr(ep, "expert_labelled", False)):
                continue
            if self.config.families is not None and ep.family not in self.config.families:
                continue
            keep.append(i)
        if not keep:
            raise ValueError(f"no episodes left in {getattr(episodes, 'root', episodes)!r} after filtering "
                             f"(only_successful={self.config.only_successful}, "
                             f"families={self.config.families})")
        self.episode_ids = keep
        self._eps = [episodes[i] for i in keep]
        # Flat step index: (local episode, t).
        self.index = np.concatenate([np.stack([np.full(len(ep.actions), j), np.arange(len(ep.actions))], 1)
                                     for j, ep in enumerate(self._eps)]).astype(np.int64)  # (N, 2)
        self._start = np.cumsum([0] + [len(ep.actions) for ep in self._eps])[:-1]
        self.effector_xy = torch.from_numpy(np.concatenate([np.asarray(ep.effector_xy, np.float32) for ep in self._eps]))
        self.effector_target_xy = torch.from_numpy(
            np.concatenate([np.asarray(ep.effector_target_xy, np.float32) for ep in self._eps]))
        self.actions = torch.from_numpy(np.concatenate([np.asarray(ep.actions, np.float32) for ep in self._eps]))
        # The policy's goal-head target; only when every episode has it (older datasets do not).
        self.goal_xy = None
        if all(getattr(ep, "goal_xy", None) is not None for ep in self._eps):
            self.goal_xy = torch.from_numpy(np.concatenate([np.asarray(ep.goal_xy, np.float32) for ep in self._eps]))
        self.blocks_xy = None
        if all(getattr(ep, "blocks_xy", None) is not None for ep in self._eps):
            self.blocks_xy = torch.from_numpy(np.concatenate([np.asarray(ep.blocks_xy, np.float32) for ep in self._eps]))
        self.instructions = [s for ep in self._eps for s in ep.low_level_instructions]  # (N,) str
        self.unique_instructions = sorted(set(self.instructions))
        lookup = {s: i for i, s in enumerate(self.unique_instructions)}
        self.instruction_ids = torch.tensor([lookup[s] for s in self.instructions])  # (N,)
        self.instruction_embeddings = None
        if encoder is not None:
            self.instruction_embeddings = torch.from_numpy(encoder.encode(self.unique_instructions))  # (U, D)
        # History: global row of t-1-i clamped to the episode start, per step.
        k = self.config.history_length
        t = torch.from_numpy(self.index[:, 1])
        start = torch.from_numpy(self._start[self.index[:, 0]])
        offsets = torch.arange(1, k + 1)
        self._history_rows = (start[:, None] + (t[:, None] - offsets[None]).clamp(min=0))  # (N, k)
        # Anchor: first row of the run of equal instructions this step belongs to, in its episode.
        rows = np.arange(len(self.index))
        new_run = np.ones(len(rows), bool)
        new_run[1:] = (self.index[1:, 0] != self.index[:-1, 0]) | \
            np.array([a != b for a, b in zip(self.instructions[1:], self.instructions[:-1])], bool)
        self.anchor_rows = torch.from_numpy(np.maximum.accumulate(np.where(new_run, rows, 0)))  # (N,)
        self.frames = None
        if self.config.preload:
            self.frames = torch.from_numpy(np.concatenate([np.asarray(ep.rgb) for ep in self._eps]))  # (N, H, W, 3)

    def __len__(self) -> int:
        return len(self.index)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the stored frames."""
        h, w = self._eps[0].rgb.shape[1:3]
        return int(w), int(h)

    def _rgb(self, rows: np.ndarray) -> torch.Tensor:
        if self.frames is not None:
            return self.frames[torch.as_tensor(rows)]
        return torch.from_numpy(np.stack([np.asarray(self._eps[self.index[r, 0]].rgb[self.index[r, 1]])
                                          for r in rows]))

    def get_batch(self, rows) -> dict:
        """Batch of the given flat step indices, one gather per field (fast with preload=True)."""
        batch = self.get_state_batch(rows)
        rows = np.asarray(rows, np.int64)
        batch["rgb"] = self._rgb(rows)                                           # (B, H, W, 3) uint8
        if self.config.anchors:
            a = self.anchor_rows[torch.from_numpy(rows)]
            batch["anchor_rgb"] = self._rgb(a.numpy())                            # (B, H, W, 3) uint8
            batch["anchor_effector_xy"] = self.effector_xy[a]                     # (B, 2)
            batch["anchor_effector_target_xy"] = self.effector_target_xy[a]       # (B, 2)
            batch["anchor_effector_history"] = self.effector_xy[self._history_rows[a]]  # (B, k, 2)
        return batch

    def get_state_batch(self, rows) -> dict:
        """get_batch without frames or anchors: what a state-only head trains on (no image is read)."""
        rows = np.asarray(rows, np.int64)
        if rows.ndim != 1 or len(rows) == 0 or rows.min() < 0 or rows.max() >= len(self):
            raise ValueError(f"row indices must be a non-empty 1-D array within [0, {len(self)}), got {rows!r}")
        r = torch.from_numpy(rows)
        batch = {
            "effector_xy": self.effector_xy[r],                                  # (B, 2)
            "effector_target_xy": self.effector_target_xy[r],                    # (B, 2)
            "effector_history": self.effector_xy[self._history_rows[r]],         # (B, k, 2)
            "action": self.actions[r],                                           # (B, action_dim)
            "instruction_id": self.instruction_ids[r],                           # (B,)
            "episode": torch.from_numpy(self.index[rows, 0]),
            "t": torch.from_numpy(self.index[rows, 1]),
        }
        if self.instruction_embeddings is not None:
            batch["latent"] = self.instruction_embeddings[self.instruction_ids[r]]  # (B, D)
        if self.goal_xy is not None:
            batch["aux_target"] = self.goal_xy[r]                                # (B, 4)
        if self.blocks_xy is not None:
            batch["blocks_target"] = self.blocks_xy[r]                           # (B, 8, 2)
        return batch

    def __getitem__(self, i: int) -> dict:
        if not 0 <= int(i) < len(self):
            raise IndexError(f"step {i} out of range [0, {len(self)})")
        item = {k: v[0] for k, v in self.get_batch([int(i)]).items()}
        item["instruction"] = self.instructions[int(i)]
        return item

    def compute_stats(self) -> dict:
        """Normalisation stats for PolicyModel.set_normalization (from all kept steps)."""
        state = torch.cat([self.effector_xy, self.effector_target_xy], 1)        # (N, 4)
        k = max(1, self.config.history_length)
        disp = self.effector_xy[:, None, :] - self.effector_xy[self._history_rows[:, :k]] \
            if self.config.history_length else self.actions[:, None, :2]        # (N, k, 2)
        stats = {"action_mean": self.actions.mean(0), "action_std": self.actions.std(0),
                 "state_mean": state.mean(0), "state_std": state.std(0),
                 "history_std": disp.reshape(-1, 2).std(0)}
        if self.instruction_embeddings is not None:
            # Over distinct instructions (each once), floored so near-constant dims are not blown up.
            emb = self.instruction_embeddings                                 # (U, D)
            std = emb.std(0) if len(emb) > 1 else torch.ones(emb.shape[1])
            stats["latent_mean"] = emb.mean(0)
            stats["latent_std"] = std.clamp(min=0.1 * float(std.median()) + 1e-6)
        if self.goal_xy is not None:
            known = self.goal_xy[torch.isfinite(self.goal_xy).all(1)]             # (n, 4)
            if len(known) > 1:
                stats["aux_mean"], stats["aux_std"] = known.mean(0), known.std(0)
        return stats


class PandaStepDataset:
    """Steps of a `PandaEpisodeDataset` for the planner trainer (`lcb train lcb --robot panda`).

    The policy's fields (rgb_static, rgb_gripper, proprio, action, latent; target / waypoint for a
    policy with target_input / waypoint_head) come from
    train_panda_policy.PandaStepData: frames reduced to the policy's input sizes exactly as its own
    training reduced them. `rgb` is the static camera at the stored size, the planner's image
    (lcb_batches resizes it with resize_rgb, as Planner.plan resizes the rendered frame).
    `episodes`, `episode_ids`, `index` and `get_batch` are StepDataset's, so PlannerBatchSampler
    serves both robots.
    """

    def __init__(self, episodes, static_size: int, gripper_size: int, encoder, with_target: bool = False,
                 with_waypoint: bool = False):
        from lcb_ros.training.train_panda_policy import PandaStepData

        self.episodes = [episodes[i] for i in range(len(episodes))]
        if not self.episodes:
            raise ValueError(f"no successful panda episodes in {str(getattr(episodes, 'root', episodes))!r}")
        self.episode_ids = list(range(len(self.episodes)))
        self.policy_data = PandaStepData(self.episodes, static_size, gripper_size, encoder, with_target,
                                         with_waypoint)
        self.index = np.concatenate([np.stack([np.full(len(ep), j), np.arange(len(ep))], 1)
                                     for j, ep in enumerate(self.episodes)]).astype(np.int64)  # (N, 2)
        self.frames = torch.from_numpy(np.concatenate([np.asarray(ep.rgb_static) for ep in self.episodes]))

    def __len__(self) -> int:
        return len(self.index)

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the stored static frames."""
        h, w = self.frames.shape[1:3]
        return int(w), int(h)

    def get_batch(self, rows) -> dict:
        rows = np.asarray(rows, np.int64)
        if rows.ndim != 1 or len(rows) == 0 or rows.min() < 0 or rows.max() >= len(self):
            raise ValueError(f"row indices must be a non-empty 1-D array within [0, {len(self)}), got {rows!r}")
        batch = self.policy_data.get_batch(rows)
        batch["rgb"] = self.frames[torch.from_numpy(rows)]                        # (B, s, s, 3) uint8
        batch["episode"], batch["t"] = (torch.from_numpy(self.index[rows, i]) for i in (0, 1))
        return batch
