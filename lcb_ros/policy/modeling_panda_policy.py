"""The 7-DoF Panda policy π_θ(o_t, z): two cameras + proprioception + conditioning latent -> action.

The pushing policy's design (modeling_policy.py) with a second camera and a 7-D head; its building
blocks (FiLMEncoder, random_shift) are imported, not copied:
- one FiLM-conditioned conv encoder per camera (static and wrist), each with spatial-softmax
  keypoints + pooled features, so the latent decides *what* to look at inside both encoders;
- the 15 proprioception values standardised with dataset stats (the last gripper command is one of
  them, which is the gripper's only memory: no frame history is needed for it);
- an MLP head with 6 + 1 outputs.

Action head (why this split): Δposition and Δeuler are continuous; they are regressed in
dataset-normalised units (MSE), un-normalised and clipped to [-1, 1] like the pushing policy.
The gripper command is binary in the data (-1 close / +1 open) and the simulator only reads its
sign, so it is a *binary classification*: one logit, trained with BCE against "open", executed as
+1 when p(open) >= 0.5 else -1. Regressing ±1 with MSE would average to ~0 near grasps, where the
sign flips; a logit keeps the decision sharp and gives a calibrated probability to log.

Batch layout (dict of tensors, B = batch):
    rgb_static  (B, S, S, 3) uint8   static camera at config.static_size (or an integer multiple)
    rgb_gripper (B, G, G, 3) uint8   wrist camera at config.gripper_size (or an integer multiple)
    proprio     (B, 15) float32      sim_bridge.panda.constants.PROPRIO_FIELDS
    latent      (B, latent_dim)      z: text embedding or z_ACT (gradients flow into it)
    action      (B, 7) float32       expert action in [-1, 1], gripper ±1 (only for forward/loss)
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from lcb_ros.policy.checkpoint_io import SafetensorsCheckpoint
from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.modeling_policy import FiLMEncoder, random_shift

NORM_BUFFERS = ("action_mean", "action_std", "proprio_mean", "proprio_std", "latent_mean", "latent_std")


def to_image(rgb: torch.Tensor, size: int, name: str) -> torch.Tensor:
    """(B, fS, fS, 3) uint8 -> (B, 3, S, S) float in [-0.5, 0.5]; integer multiples are box-averaged."""
    if rgb.ndim != 4 or rgb.shape[3] != 3 or rgb.shape[1] != rgb.shape[2] or rgb.shape[1] % size:
        raise ValueError(f"{name} batch has shape {tuple(rgb.shape)}, expected (B, {size}, {size}, 3) "
                         f"or an integer multiple of it")
    image = rgb.permute(0, 3, 1, 2).float().div(255.0).sub(0.5)              # (B, 3, fS, fS)
    factor = rgb.shape[1] // size
    if factor > 1:  # the same box filter lcb_ros.image_ops.resize_rgb applies at run time
        image = F.avg_pool2d(image, factor)                                   # (B, 3, S, S)
    return image


class PandaPolicyModel(SafetensorsCheckpoint, nn.Module):
    """π_θ(o_t, z). `forward(batch) -> (loss, loss_dict)`; `predict(batch) -> (B, 7)` actions."""

    config_class = PandaPolicyConfig
    weights_metadata = {"format": "pt", "robot": "panda"}

    def __init__(self, config: PandaPolicyConfig):
        super().__init__()
        self.config = c = config
        self.static_encoder = FiLMEncoder(c.encoder_config(c.static_size))
        self.gripper_encoder = FiLMEncoder(c.encoder_config(c.gripper_size))
        self.latent_proj = nn.Sequential(nn.Linear(c.latent_dim, c.hidden_dim), nn.ReLU())
        in_dim = self.static_encoder.out_dim + self.gripper_encoder.out_dim + c.proprio_dim + c.hidden_dim
        layers: list[nn.Module] = []
        for _ in range(c.head_layers - 1):
            layers += [nn.Linear(in_dim, c.hidden_dim), nn.ReLU()]
            in_dim = c.hidden_dim
        layers.append(nn.Linear(in_dim, c.continuous_dim + 1))                # 6 deltas + gripper logit
        self.head = nn.Sequential(*layers)
        # Dataset normalisation, saved with the weights; identity until set_normalization().
        self.register_buffer("action_mean", torch.zeros(c.continuous_dim))
        self.register_buffer("action_std", torch.ones(c.continuous_dim))
        self.register_buffer("proprio_mean", torch.zeros(c.proprio_dim))
        self.register_buffer("proprio_std", torch.ones(c.proprio_dim))
        # Per-dimension standardisation of z over the training instructions (see PolicyModel).
        self.register_buffer("latent_mean", torch.zeros(c.latent_dim))
        self.register_buffer("latent_std", torch.ones(c.latent_dim))

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    def set_normalization(self, stats: dict) -> None:
        """stats: action_mean/std (6,), proprio_mean/std (15,), optionally latent_mean/std (latent_dim,)."""
        for name in NORM_BUFFERS:
            if name.startswith("latent") and name not in stats:
                continue
            value = torch.as_tensor(stats[name], dtype=torch.float32)
            buf = getattr(self, name)
            if value.shape != buf.shape:
                raise ValueError(f"{name} has shape {tuple(value.shape)}, expected {tuple(buf.shape)}")
            buf.copy_(value.clamp(min=1e-6) if name.endswith("std") else value)

    def _outputs(self, batch: dict) -> torch.Tensor:
        c = self.config
        latent = batch["latent"].float()
        if latent.ndim != 2 or latent.shape[1] != c.latent_dim:
            raise ValueError(f"latent batch has shape {tuple(latent.shape)}, expected (B, {c.latent_dim})")
        proprio = batch["proprio"].float()
        if proprio.ndim != 2 or proprio.shape[1] != c.proprio_dim:
            raise ValueError(f"proprio batch has shape {tuple(proprio.shape)}, expected (B, {c.proprio_dim})")
        static = to_image(batch["rgb_static"], c.static_size, "rgb_static")      # (B, 3, S, S)
        wrist = to_image(batch["rgb_gripper"], c.gripper_size, "rgb_gripper")    # (B, 3, G, G)
        latent = (latent - self.latent_mean) / self.latent_std                  # (B, D)
        if self.training:
            if c.shift_augment_px > 0:
                static = random_shift(static, c.shift_augment_px)
                wrist = random_shift(wrist, c.shift_augment_px)
            if c.latent_noise_std > 0:
                latent = latent + c.latent_noise_std * torch.randn_like(latent)
            if c.latent_dropout > 0:
                latent = F.dropout(latent, c.latent_dropout)
        features = torch.cat([
            self.static_encoder(static, latent),                                # (B, 2K + C)
            self.gripper_encoder(wrist, latent),                                # (B, 2K + C)
            (proprio - self.proprio_mean) / self.proprio_std,                   # (B, 15)
            self.latent_proj(latent),                                           # (B, hidden)
        ], dim=1)
        return self.head(features)                                              # (B, 7)

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """MSE on the 6 normalised deltas + gripper_loss_weight · BCE(open). Differentiable w.r.t. latent."""
        out = self._outputs(batch)                                              # (B, 7)
        action = batch["action"].float()                                        # (B, 7)
        target = (action[:, :6] - self.action_mean) / self.action_std           # (B, 6)
        mse = F.mse_loss(out[:, :6], target)
        is_open = (action[:, 6] >= 0).float()                                   # (B,)
        bce = F.binary_cross_entropy_with_logits(out[:, 6], is_open)
        loss = mse + self.config.gripper_loss_weight * bce
        with torch.no_grad():
            l1 = ((out[:, :6] - target) * self.action_std).abs().mean()
            accuracy = ((out[:, 6] >= 0).float() == is_open).float().mean()
        return loss, {"loss": loss.item(), "mse": mse.item(), "bce": bce.item(), "l1": l1.item(),
                      "gripper_acc": accuracy.item()}

    def predict(self, batch: dict) -> torch.Tensor:
        """(B, 7) executable actions: deltas un-normalised and clipped to [-1, 1]; gripper ±1."""
        out = self._outputs(batch)                                              # (B, 7)
        deltas = (out[:, :6] * self.action_std + self.action_mean).clamp(-1.0, 1.0)  # (B, 6)
        gripper = torch.where(out[:, 6:] >= 0, 1.0, -1.0)                       # logit >= 0 <=> p(open) >= 0.5
        return torch.cat([deltas, gripper], dim=1)

    @torch.inference_mode()
    def select_action(self, batch: dict) -> torch.Tensor:
        """predict() in eval mode without gradients (what the runner calls)."""
        was_training = self.training
        self.eval()
        try:
            return self.predict(batch)
        finally:
            self.train(was_training)
