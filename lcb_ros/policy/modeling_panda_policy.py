"""The 7-DoF Panda policy π_θ(o_t, z): two cameras + proprioception + conditioning latent -> action.

The pushing policy's design (modeling_policy.py) with a second camera and a 7-D head; its building
blocks (film_encoder.py: FiLMEncoder, random_shift) are imported, not copied:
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
    target      (B, 6) float32       commanded TCP target xyz + euler (only with config.target_input)
    waypoint    (B, 4) float32       expert's phase goal x, y, z, yaw (training only, config.waypoint_head)
    task        (B,) int64           task index in TASK_NAMES (training only, config.task_loss_weight > 0)
    action_chunk (B, k, 7) float32   this and the next k - 1 expert actions (training, config.action_chunk = k)
    latent      (B, latent_dim)      z: text embedding or z_ACT (gradients flow into it)
    action      (B, 7) float32       expert action in [-1, 1], gripper ±1 (only for forward/loss)
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from lcb_ros.policy.checkpoint_io import SafetensorsCheckpoint
from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.film_encoder import FiLMEncoder, random_shift

NORM_BUFFERS = ("action_mean", "action_std", "proprio_mean", "proprio_std", "latent_mean", "latent_std")
TARGET_BUFFERS = ("target_offset_mean", "target_offset_std")
TARGET_DIM = 6  # commanded TCP target: xyz, euler xyz
WAYPOINT_BUFFERS = ("waypoint_mean", "waypoint_std")
WAYPOINT_DIM = 4  # expert phase goal: x, y, z, yaw
# The predicted waypoint minus the measured TCP (m, m, m, rad) reaches the action head in these
# units: one action step moves 0.02 m / 0.05 rad, a whole approach about 0.2 m / 1.5 rad.
WAYPOINT_OFFSET_SCALE = (0.05, 0.05, 0.05, 0.5)


def target_offset(target: torch.Tensor, proprio: torch.Tensor) -> torch.Tensor:
    """(B, 6) commanded target minus measured TCP pose: Δxyz, and Δeuler wrapped into [-π, π)
    (roll sits at ±π pointing down, so a raw difference would jump by 2π)."""
    if target.ndim != 2 or target.shape[1] != TARGET_DIM:
        raise ValueError(f"target batch has shape {tuple(target.shape)}, expected (B, {TARGET_DIM})")
    position = target[:, :3] - proprio[:, :3]                                   # (B, 3)
    angles = torch.remainder(target[:, 3:6] - proprio[:, 3:6] + torch.pi, 2 * torch.pi) - torch.pi  # (B, 3)
    return torch.cat([position, angles], dim=1)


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
        self.task_head = nn.Linear(c.hidden_dim, c.num_tasks) if c.task_loss_weight > 0 else None
        in_dim = self.static_encoder.out_dim + self.gripper_encoder.out_dim + c.proprio_dim + c.hidden_dim
        in_dim += TARGET_DIM if c.target_input else 0
        self.waypoint_head = None
        if c.waypoint_head:   # from the same features the action head reads, before the offset joins them
            self.waypoint_head = nn.Sequential(nn.Linear(in_dim, c.hidden_dim), nn.ReLU(),
                                               nn.Linear(c.hidden_dim, WAYPOINT_DIM))
            in_dim += WAYPOINT_DIM
        layers: list[nn.Module] = []
        for _ in range(c.head_layers - 1):
            layers += [nn.Linear(in_dim, c.hidden_dim), nn.ReLU()]
            in_dim = c.hidden_dim
        layers.append(nn.Linear(in_dim, (c.continuous_dim + 1) * c.action_chunk))  # k x (6 deltas + gripper logit)
        self.head = nn.Sequential(*layers)
        # Dataset normalisation, saved with the weights; identity until set_normalization().
        self.register_buffer("action_mean", torch.zeros(c.continuous_dim))
        self.register_buffer("action_std", torch.ones(c.continuous_dim))
        self.register_buffer("proprio_mean", torch.zeros(c.proprio_dim))
        self.register_buffer("proprio_std", torch.ones(c.proprio_dim))
        # Per-dimension standardisation of z over the training instructions (see PolicyModel).
        self.register_buffer("latent_mean", torch.zeros(c.latent_dim))
        self.register_buffer("latent_std", torch.ones(c.latent_dim))
        if c.target_input:
            self.register_buffer("target_offset_mean", torch.zeros(TARGET_DIM))
            self.register_buffer("target_offset_std", torch.ones(TARGET_DIM))
        if c.waypoint_head:
            self.register_buffer("waypoint_mean", torch.zeros(WAYPOINT_DIM))
            self.register_buffer("waypoint_std", torch.ones(WAYPOINT_DIM))
            self.register_buffer("waypoint_offset_scale", torch.tensor(WAYPOINT_OFFSET_SCALE), persistent=False)

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    def set_normalization(self, stats: dict) -> None:
        """stats: action_mean/std (6,), proprio_mean/std (15,), optionally latent_mean/std (latent_dim,);
        target_offset_mean/std (6,) with config.target_input, waypoint_mean/std (4,) with waypoint_head."""
        names = NORM_BUFFERS + (TARGET_BUFFERS if self.config.target_input else ()) + \
            (WAYPOINT_BUFFERS if self.config.waypoint_head else ())
        for name in names:
            if name.startswith("latent") and name not in stats:
                continue
            value = torch.as_tensor(stats[name], dtype=torch.float32)
            buf = getattr(self, name)
            if value.shape != buf.shape:
                raise ValueError(f"{name} has shape {tuple(value.shape)}, expected {tuple(buf.shape)}")
            buf.copy_(value.clamp(min=1e-6) if name.endswith("std") else value)

    def _outputs(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """(B, 7) head outputs; the standardised waypoint prediction (B, 4) and the task logits
        (B, num_tasks), each None without its head."""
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
        language = self.latent_proj(latent)                                     # (B, hidden)
        task_logits = None if self.task_head is None else self.task_head(language)  # (B, tasks)
        parts = [
            self.static_encoder(static, latent),                                # (B, 2K + C)
            self.gripper_encoder(wrist, latent),                                # (B, 2K + C)
            (proprio - self.proprio_mean) / self.proprio_std,                   # (B, 15)
            language,                                                           # (B, hidden)
        ]
        if c.target_input:
            if "target" not in batch:
                raise ValueError("this policy reads the commanded target (config.target_input): the batch "
                                 "needs 'target' (B, 6)")
            offset = target_offset(batch["target"].float(), proprio)            # (B, 6)
            parts.append((offset - self.target_offset_mean) / self.target_offset_std)
        features = torch.cat(parts, dim=1)
        if self.waypoint_head is None:
            return self.head(features), None, task_logits                       # (B, 7)
        waypoint = self.waypoint_head(features)                                 # (B, 4) standardised
        goal = waypoint * self.waypoint_std + self.waypoint_mean                # (B, 4) m, m, m, rad
        here = torch.cat([proprio[:, :3], proprio[:, 5:6]], dim=1)              # (B, 4) tcp xyz, yaw
        offset = goal - here                                                    # (B, 4)
        offset = torch.cat([offset[:, :3], torch.remainder(offset[:, 3:] + torch.pi, 2 * torch.pi) - torch.pi], 1)
        offset = offset / self.waypoint_offset_scale                            # (B, 4)
        return self.head(torch.cat([features, offset], dim=1)), waypoint, task_logits  # (B, 7), (B, 4)

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """MSE on the 6 normalised deltas + gripper_loss_weight · BCE(open). Differentiable w.r.t. latent."""
        out, waypoint, task_logits = self._outputs(batch)                       # (B, 7k), (B, 4) | None
        out = out.view(len(out), self.config.action_chunk, 7)                   # (B, k, 7)
        # without a chunk (the planner's policy term) only this step's action is supervised
        action = batch["action_chunk"].float() if "action_chunk" in batch else batch["action"].float()[:, None]
        out = out[:, :action.shape[1]]                                          # (B, k', 7)
        target = (action[..., :6] - self.action_mean) / self.action_std         # (B, k', 6)
        mse = F.mse_loss(out[..., :6], target)
        is_open = (action[..., 6] >= 0).float()                                 # (B, k')
        bce = F.binary_cross_entropy_with_logits(out[..., 6], is_open)
        loss = mse + self.config.gripper_loss_weight * bce
        logs = {}
        if waypoint is not None and "waypoint" in batch:  # the planner's policy term has no waypoints
            want = (batch["waypoint"].float() - self.waypoint_mean) / self.waypoint_std  # (B, 4)
            waypoint_mse = F.mse_loss(waypoint, want)
            loss = loss + self.config.waypoint_loss_weight * waypoint_mse
            with torch.no_grad():
                err = ((waypoint - want) * self.waypoint_std)[:, :3].norm(dim=1).mean()
            logs = {"waypoint_mse": waypoint_mse.item(), "waypoint_cm": 100 * err.item()}
        if task_logits is not None and "task" in batch:
            task_ce = F.cross_entropy(task_logits, batch["task"].long())
            loss = loss + self.config.task_loss_weight * task_ce
            with torch.no_grad():
                task_acc = (task_logits.argmax(1) == batch["task"].long()).float().mean()
            logs.update(task_ce=task_ce.item(), task_acc=task_acc.item())
        with torch.no_grad():
            l1 = ((out[:, 0, :6] - target[:, 0]) * self.action_std).abs().mean()
            accuracy = ((out[:, 0, 6] >= 0).float() == is_open[:, 0]).float().mean()
        return loss, {"loss": loss.item(), "mse": mse.item(), "bce": bce.item(), "l1": l1.item(),
                      "gripper_acc": accuracy.item(), **logs}

    def predict_chunk(self, batch: dict) -> torch.Tensor:
        """(B, k, 7) executable actions for this step and the next k - 1: deltas un-normalised and
        clipped to [-1, 1]; gripper ±1."""
        out = self._outputs(batch)[0].view(-1, self.config.action_chunk, 7)     # (B, k, 7)
        deltas = (out[..., :6] * self.action_std + self.action_mean).clamp(-1.0, 1.0)  # (B, k, 6)
        gripper = torch.where(out[..., 6:] >= 0, 1.0, -1.0)                     # logit >= 0 <=> p(open) >= 0.5
        return torch.cat([deltas, gripper], dim=2)

    def predict(self, batch: dict) -> torch.Tensor:
        """(B, 7) this step's executable action (the chunk's first)."""
        return self.predict_chunk(batch)[:, 0]

    @torch.inference_mode()
    def select_action(self, batch: dict, chunk: bool = False) -> torch.Tensor:
        """predict() (or predict_chunk() with chunk=True) in eval mode without gradients."""
        was_training = self.training
        self.eval()
        try:
            return self.predict_chunk(batch) if chunk else self.predict(batch)
        finally:
            self.train(was_training)
