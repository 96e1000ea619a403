"""A checkpoint's planner and policy, for benchmarks that read the policy's goal head under z_ACT.

latent_choice.py and next_to_direction.py ask the planner as `lcb eval --methods lcb` does and
read the goal head on the same frame the runner would see; this is that shared part.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


class GoalReader:
    def __init__(self, checkpoint: str | Path):
        from lcb_ros.planner import Planner
        from lcb_ros.policy import PolicyModel, PolicyRunner
        from lcb_ros.text_encoder import TextEncoder

        checkpoint = Path(checkpoint)
        self.planner = Planner.from_pretrained(checkpoint / "planner")
        self.policy = PolicyModel.from_pretrained(checkpoint / "policy").eval()
        self.encoder = TextEncoder.load()
        self._batcher = PolicyRunner(self.policy)  # its _prepare builds the batch exactly as the runner does

    def z_act(self, obs, family: str, request: str) -> np.ndarray | None:
        """z_ACT for `request` on this frame, asked as `lcb eval` asks (one user turn, short mode)."""
        from lcb_ros.chat_data import request_message

        content = request_message(family, request, None)
        return self.planner.plan(obs.rgb, [{"role": "user", "content": content}], mode="short").z_act

    def goal(self, obs, z) -> np.ndarray:
        """(4,) the goal head's block xy + goal xy (m) on this frame under latent z."""
        import torch

        self._batcher.reset()
        batch = self._batcher._prepare(obs)
        batch["latent"] = torch.as_tensor(np.asarray(z, np.float32))[None]
        return self.policy.predict_goal(batch)[0].numpy()
