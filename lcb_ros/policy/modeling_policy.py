"""The language-conditioned policy π_θ(o_t, z): image + proprioception + conditioning latent -> action.

Design (sized for 2 CPU cores, in the spirit of Language-Table's LAVA but much smaller):
- image encoder trained from scratch (film_encoder.py): 3x3/5x5 convs (stride per stage,
  config.conv_strides) with GroupNorm over the image plus two pixel-coordinate channels; after
  every stage the latent modulates the features (FiLM), so *which* block matters is decided
  inside the encoder;
- a spatial softmax turns the last feature maps into keypoint coordinates (pushing is about
  where things are), plus a global average pool for appearance;
- a goal head predicts the table xy of the named block and of its goal (config.aux_dim = 4),
  supervised with the expert's goal when the batch carries one; its output, and the displacements
  effector -> block -> goal it implies, feed the action head;
- goal memory (config.goal_memory): the same head's prediction on the frame where the current
  instruction began also feeds the action head (relative goals are relative to the start);
- proprioception: effector xy and target xy (normalised with dataset stats), and the displacement
  of the effector over the last `history_length` steps (cheap frame history: it carries velocity);
- an MLP head regresses the action in dataset-normalised units; `predict` undoes the
  normalisation and clips to the valid range. With config.action_head_input = "goal" the head is
  a goal-conditioned controller: it sees only proprioception and the goal head's points (in
  training, the expert's own points: goal_teacher_forcing), so perception (image + z -> where
  the block is and where it must go) and control (how to push it there) are learned separately
  and joined at run time; gradients still flow from the action to z through the goal head.

Batch layout (dict of tensors, B = batch):
    rgb                (B, H, W, 3) uint8    camera at config.image_height x image_width (or an integer
                                             multiple of it: then box-averaged down inside the model)
    effector_xy        (B, 2) float32        measured effector position (m)
    effector_target_xy (B, 2) float32        commanded target position (m)
    effector_history   (B, history_length, 2) float32, effector_xy at t-1 .. t-k (clamped at 0)
    latent             (B, latent_dim) float32  z: text embedding or z_ACT (gradients flow into it)
    action             (B, action_dim) float32  expert action in metres (only for forward/loss)
    aux_target         (B, aux_dim) float32     optional, forward only: block xy + goal xy (m);
                                                 rows with NaN are left out of the goal loss
    goal memory, optional (goal_memory models): either
      goal_memory      (B, 4) float32           the goal head's output (m) at the instruction's
                                                 first frame (what PolicyRunner keeps), or
      anchor_rgb, anchor_effector_xy, anchor_effector_target_xy, anchor_effector_history
                                                 that first step's inputs (training: the memory is
                                                 computed from them without gradient);
      neither: the current frame is the first one (memory = this step's prediction)
    goal_override      (B, 4) float32, optional     block xy + goal xy (m) used instead of the goal
                                                 head's output (NaN rows keep the prediction):
                                                 drive the policy by points, or test its control alone
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from lcb_ros.policy.block_slots import BlockSlots, slot_losses
from lcb_ros.policy.checkpoint_io import SafetensorsCheckpoint
from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.film_encoder import FiLMEncoder, random_shift

# Displacements effector -> block -> goal are fed to the head in units of this many metres (the
# board is 0.45 x 0.61 m; a push is 0.05-0.25 m).
DISPLACEMENT_SCALE = 0.1
# The commanded target leads the measured effector by at most a few centimetres.
TARGET_LEAD_SCALE = 0.02


def goal_displacements(goal_m: torch.Tensor, effector_xy: torch.Tensor) -> torch.Tensor:
    """(B, 4) effector -> block and block -> goal, in DISPLACEMENT_SCALE units; goal_m (B, 4) metres."""
    return torch.cat([goal_m[:, :2] - effector_xy, goal_m[:, 2:] - goal_m[:, :2]], 1) / DISPLACEMENT_SCALE


class PolicyModel(SafetensorsCheckpoint, nn.Module):
    """π_θ(o_t, z). `forward(batch) -> (loss, loss_dict)`; `predict(batch) -> (B, action_dim)` actions."""

    config_class = PolicyConfig

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config
        c = config
        self.encoder = FiLMEncoder(c)
        self.latent_proj = nn.Sequential(nn.Linear(c.latent_dim, c.hidden_dim), nn.ReLU())
        self.slots = BlockSlots(c.num_block_slots, c.latent_dim) if c.num_block_slots else None
        feat_dim = self.encoder.out_dim + c.state_dim + 2 * c.history_length + c.hidden_dim
        feat_dim += self.slots.out_dim if self.slots is not None else 0
        self.aux_head = None
        if c.aux_dim:
            self.aux_head = nn.Sequential(nn.Linear(feat_dim, c.hidden_dim), nn.ReLU(),
                                          nn.Linear(c.hidden_dim, c.aux_dim))
        # The head sees the goal prediction and, when proprioception is there, the displacements
        # effector -> block and block -> goal it implies; with goal memory, also the remembered
        # prediction and the displacements effector -> remembered goal, block -> remembered goal.
        in_dim = feat_dim + c.aux_dim + (4 if c.aux_dim and c.state_dim else 0)
        in_dim += (4 + 4) if c.goal_memory else 0
        if c.action_head_input == "goal":
            in_dim = c.state_dim + 2 * c.history_length + c.aux_dim + 4 + 2
        layers: list[nn.Module] = []
        for _ in range(c.head_layers - 1):
            layers += [nn.Linear(in_dim, c.hidden_dim), nn.ReLU()]
            in_dim = c.hidden_dim
        layers.append(nn.Linear(in_dim, c.action_dim))
        self.head = nn.Sequential(*layers)
        # Dataset normalisation, saved with the weights; identity until set_normalization().
        self.register_buffer("action_mean", torch.zeros(c.action_dim))
        self.register_buffer("action_std", torch.ones(c.action_dim))
        self.register_buffer("state_mean", torch.zeros(c.state_dim))
        self.register_buffer("state_std", torch.ones(c.state_dim))
        self.register_buffer("history_std", torch.ones(2))
        # Instruction embeddings differ by a few per cent ("to the left of" vs "to the right of":
        # cosine 0.994); standardising each latent dimension over the training instructions
        # turns those differences into O(1) inputs for FiLM.
        self.register_buffer("latent_mean", torch.zeros(c.latent_dim))
        self.register_buffer("latent_std", torch.ones(c.latent_dim))
        self.register_buffer("aux_mean", torch.zeros(c.aux_dim))
        self.register_buffer("aux_std", torch.ones(c.aux_dim))

    # ----- normalisation -------------------------------------------------------------------
    def set_normalization(self, stats: dict) -> None:
        """stats: action_mean/action_std (action_dim,), state_mean/state_std (state_dim,), history_std (2,),
        optionally latent_mean/latent_std (latent_dim,) and aux_mean/aux_std (aux_dim,)."""
        for name in ("action_mean", "action_std", "state_mean", "state_std", "history_std",
                     "latent_mean", "latent_std", "aux_mean", "aux_std"):
            if name.startswith(("latent", "aux")) and name not in stats:
                continue
            value = torch.as_tensor(stats[name], dtype=torch.float32)
            buf = getattr(self, name)
            if value.shape != buf.shape:
                raise ValueError(f"{name} has shape {tuple(value.shape)}, expected {tuple(buf.shape)}")
            if name.endswith("std"):
                value = value.clamp(min=1e-6)
            buf.copy_(value)

    def latent_code(self, latent: torch.Tensor, augment: bool = False) -> dict[str, torch.Tensor]:
        """Everything the network computes from z alone, as named tensors (B first): FiLM's folded
        affines, the block-slot choice and latent_proj. The runner computes it once per latent
        and reuses it at every step the latent stays the same; `predict(batch, code)` takes it.
        augment: the training-time latent noise and dropout (forward() turns it on in training)."""
        c = self.config
        latent = latent.float()
        if latent.ndim != 2 or latent.shape[1] != c.latent_dim:
            raise ValueError(f"latent batch has shape {tuple(latent.shape)}, expected (B, {c.latent_dim})")
        latent = self.standardize_latent(latent)                           # (B, latent_dim)
        if augment and c.latent_noise_std > 0:
            latent = latent + c.latent_noise_std * torch.randn_like(latent)  # in standardised units
        if augment and c.latent_dropout > 0:
            latent = F.dropout(latent, c.latent_dropout)
        code = self.encoder.latent_code(latent)
        if self.slots is not None:
            code["slot_logits"], code["slot_probs"] = self.slots.selection(latent)  # (B, 2, S) each
        code["latent_proj"] = self.latent_proj(latent)                     # (B, hidden)
        return code

    def _features(self, batch: dict, code: dict | None = None,
                  proprio: list | None = None) -> tuple[torch.Tensor, tuple | None]:
        """(features (B, feat_dim), (slots (B, S, 2), selection logits and probabilities (B, 2, S))
        or None). code: latent_code(batch["latent"]) and proprio: _proprioception(batch), each
        computed here when not given."""
        c = self.config
        if code is None:
            code = self.latent_code(batch["latent"], augment=self.training)
        image = self._image_input(batch["rgb"])                            # (B, 3, H, W)
        if self.training and c.shift_augment_px > 0:
            image = random_shift(image, c.shift_augment_px)
        encoded = self.encoder.encode(image, code)                         # (B, enc_out)
        parts, slots = [encoded], None
        if self.slots is not None:
            slot_features, slot_xy = self.slots(self._slot_keypoints(encoded), code["slot_probs"])
            parts.append(slot_features)
            slots = (slot_xy, code["slot_logits"], code["slot_probs"])
        parts += self._proprioception(batch) if proprio is None else proprio
        parts.append(code["latent_proj"])                                  # (B, hidden)
        return torch.cat(parts, dim=1), slots

    def _proprioception(self, batch: dict) -> list[torch.Tensor]:
        """[normalised effector + target xy (B, state_dim)], [history displacements (B, 2k)]."""
        c, parts = self.config, []
        if c.state_dim:
            state = torch.cat([batch["effector_xy"], batch["effector_target_xy"]], -1).float()  # (B, 4)
            parts.append((state - self.state_mean) / self.state_std)
        if c.history_length:
            hist = batch["effector_history"].float()                      # (B, k, 2)
            disp = (batch["effector_xy"].float()[:, None, :] - hist) / self.history_std  # (B, k, 2)
            parts.append(disp.flatten(1))                                  # (B, 2k)
        return parts

    def _heads(self, batch: dict, slots_out: list | None = None,
               code: dict | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(normalised action (B, action_dim), normalised goal prediction (B, aux_dim) or None);
        slots_out, if given, receives the block-slot outputs (for the loss)."""
        proprio = self._proprioception(batch)  # the goal-conditioned head reads it too
        features, slots = self._features(batch, code, proprio)             # (B, feat_dim)
        if slots_out is not None:
            slots_out.append(slots)
        if self.aux_head is None:
            return self.head(features), None
        aux = self._goal_head(features, slots)                             # (B, aux_dim) normalised
        if "goal_override" in batch:
            aux = self._override_goal(aux, batch["goal_override"])
        if self.config.action_head_input == "goal":
            return self.head(self._controller_input(batch, aux, proprio=proprio)), aux
        parts = [features, aux]
        goal_m = aux * self.aux_std + self.aux_mean                        # (B, 4): block xy, goal xy
        ee = batch["effector_xy"].float() if self.config.state_dim else None  # (B, 2)
        if ee is not None:
            parts.append(goal_displacements(goal_m, ee))
        if self.config.goal_memory:
            memory = self._goal_memory(batch, goal_m)                      # (B, 4) metres, no gradient
            ref = ee if ee is not None else goal_m[:, :2]
            parts.append((memory - self.aux_mean) / self.aux_std)
            parts.append(torch.cat([memory[:, 2:] - ref, memory[:, 2:] - goal_m[:, :2]], 1) / DISPLACEMENT_SCALE)
        return self.head(torch.cat(parts, dim=1)), aux

    def _override_goal(self, aux: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """aux (B, 4) normalised, with the rows where `goal` (B, 4) metres is finite replaced by it."""
        goal = goal.float().to(aux.device)
        if goal.shape != aux.shape:
            raise ValueError(f"goal_override batch has shape {tuple(goal.shape)}, expected {tuple(aux.shape)}")
        given = torch.isfinite(goal).all(1)                                # (B,)
        return torch.where(given[:, None], (goal.nan_to_num() - self.aux_mean) / self.aux_std, aux)

    def _controller_input(self, batch: dict, aux: torch.Tensor, force: bool = True,
                          proprio: list | None = None) -> torch.Tensor:
        """The goal-conditioned head's input (B, in_dim): proprioception, the goal points (normalised),
        the displacements effector -> block -> goal and the target's lead over the effector.

        Training with goal_teacher_forcing > 0: rows with a known expert goal get that goal (plus
        goal_input_noise_m of Gaussian noise) in place of the prediction, so the head learns the
        expert's control law from exact points rather than around the goal head's early errors.
        With config.goal_box the goal point is then clamped into that box.
        """
        c = self.config
        goal_n = aux                                                       # (B, 4) normalised
        if force and self.training and c.goal_teacher_forcing > 0 and "aux_target" in batch:
            target = batch["aux_target"].float()                           # (B, 4) metres, NaN = unknown
            forced = torch.isfinite(target).all(1)                         # (B,)
            forced &= torch.rand(len(target), device=target.device) < c.goal_teacher_forcing
            target_n = (target.nan_to_num() - self.aux_mean) / self.aux_std  # (B, 4)
            if c.goal_input_noise_m > 0:
                target_n = target_n + c.goal_input_noise_m * torch.randn_like(target_n) / self.aux_std
            goal_n = torch.where(forced[:, None], target_n, aux)           # (B, 4)
        goal_m = goal_n * self.aux_std + self.aux_mean                     # (B, 4): block xy, goal xy
        if c.goal_box is not None:   # the goal point only: the block is where it is
            (x_min, x_max), (y_min, y_max) = c.goal_box
            goal_m = torch.cat([goal_m[:, :2], goal_m[:, 2:3].clamp(x_min, x_max),
                                goal_m[:, 3:4].clamp(y_min, y_max)], dim=1)  # (B, 4)
            goal_n = (goal_m - self.aux_mean) / self.aux_std               # (B, 4)
        ee = batch["effector_xy"].float()                                  # (B, 2)
        lead = batch["effector_target_xy"].float() - ee                    # (B, 2)
        proprio = self._proprioception(batch) if proprio is None else proprio
        return torch.cat(proprio + [goal_n, goal_displacements(goal_m, ee), lead / TARGET_LEAD_SCALE], dim=1)

    def _goal_head(self, features: torch.Tensor, slots: tuple | None) -> torch.Tensor:
        """The goal head's normalised output (B, 4). With block slots the named block is the slot z
        picked and the head only corrects it (same units: slots use the block part of the goal stats)."""
        aux = self.aux_head(features)                                      # (B, 4)
        if slots is not None:
            picked = slots[2][:, :1] @ slots[0]                            # (B, 1, 2)
            aux = torch.cat([aux[:, :2] + picked[:, 0], aux[:, 2:]], 1)     # (B, 4)
        return aux

    def _goal_only(self, batch: dict) -> torch.Tensor:
        """The goal head's normalised output (B, 4) without running the action head."""
        return self._goal_head(*self._features(batch))

    def _goal_memory(self, batch: dict, current_m: torch.Tensor) -> torch.Tensor:
        """The remembered goal (B, 4) in metres: given, computed from the anchor step, or this step's."""
        if "goal_memory" in batch:
            memory = batch["goal_memory"].float()
            if memory.shape != current_m.shape:
                raise ValueError(f"goal_memory batch has shape {tuple(memory.shape)}, expected {tuple(current_m.shape)}")
            return memory
        if "anchor_rgb" in batch:
            anchor = {k[len("anchor_"):]: v for k, v in batch.items() if k.startswith("anchor_")}
            anchor["latent"] = batch["latent"].detach()
            with torch.no_grad():
                return self._goal_only(anchor) * self.aux_std + self.aux_mean
        return current_m.detach()

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """Behaviour-cloning loss: MSE between predicted and expert action, in normalised units,
        plus aux_weight x the goal head's MSE (normalised) when the batch has aux_target.

        Differentiable w.r.t. batch["latent"]: the LCB trainer calls this on a frozen policy
        (policy.eval(); requires_grad_(False)) with latent = z_ACT to get λ1·L_policy.
        """
        slots_out: list = []
        pred, aux = self._heads(batch, slots_out)                          # (B, action_dim), (B, aux_dim)
        target = (batch["action"].float() - self.action_mean) / self.action_std  # (B, action_dim)
        mse = F.mse_loss(pred, target)
        with torch.no_grad():
            l1_m = (pred * self.action_std - target * self.action_std).abs().mean()
        logs = {"mse": mse.detach().item(), "l1_m": l1_m.item()}
        loss = mse
        if aux is not None and "aux_target" in batch:
            goal = batch["aux_target"].float()                             # (B, aux_dim) metres
            if goal.shape != aux.shape:
                raise ValueError(f"aux_target batch has shape {tuple(goal.shape)}, expected {tuple(aux.shape)}")
            known = torch.isfinite(goal).all(1)                            # (B,)
            if known.any():
                goal_n = (goal[known] - self.aux_mean) / self.aux_std       # (b, aux_dim)
                aux_mse = F.mse_loss(aux[known], goal_n)
                loss = loss + self.config.aux_weight * aux_mse
                with torch.no_grad():
                    err = (aux[known] - goal_n) * self.aux_std              # (b, aux_dim) metres
                    err_cm = 100 * err.view(len(err), -1, 2).norm(dim=-1).mean(0)  # (aux_dim/2,)
                logs["aux_mse"] = aux_mse.detach().item()
                logs["block_err_cm"] = err_cm[0].item()
                if len(err_cm) > 1:
                    logs["goal_err_cm"] = err_cm[1].item()
        if slots_out[0] is not None and "blocks_target" in batch:
            slot_xy, slot_logits, _ = slots_out[0]
            blocks = batch["blocks_target"].float()                        # (B, S, 2) metres
            if blocks.shape != slot_xy.shape:
                raise ValueError(f"blocks_target batch has shape {tuple(blocks.shape)}, expected {tuple(slot_xy.shape)}")
            mean, std = self.aux_mean[:2], self.aux_std[:2]
            moved = (batch["aux_target"].float()[:, :2] - mean) / std if "aux_target" in batch else None
            s_loss, s_logs = slot_losses(slot_xy, slot_logits, (blocks - mean) / std, moved)
            loss = loss + self.config.slot_weight * s_loss
            if "slot_mse" in s_logs:
                s_logs["slot_err_cm"] = 100 * float(s_logs["slot_mse"] ** 0.5 * std.mean())
            logs.update(s_logs)
        return loss, logs

    def controller_forward(self, batch: dict) -> tuple[torch.Tensor, dict]:
        """The goal-conditioned head's behaviour-cloning loss on state alone: `(loss, loss_dict)`.

        The head is fed the batch's expert points (aux_target, every row finite; in training plus
        goal_input_noise_m of noise) and no image, as goal_teacher_forcing = 1 does inside
        forward(); `lcb train controller` refits the head this way.
        batch: effector_xy, effector_target_xy, effector_history, aux_target, action (no rgb, no latent).
        """
        if self.config.action_head_input != "goal":
            raise ValueError(f"controller_forward needs action_head_input='goal', this policy has "
                             f"{self.config.action_head_input!r}")
        goal = batch["aux_target"].float()                                 # (B, 4) metres
        if goal.shape != (len(goal), 4) or not torch.isfinite(goal).all():
            raise ValueError(f"aux_target must be (B, 4) and finite for every row, got shape "
                             f"{tuple(goal.shape)} with {int((~torch.isfinite(goal)).any(-1).sum())} unknown rows")
        goal_n = (goal - self.aux_mean) / self.aux_std                     # (B, 4)
        if self.training and self.config.goal_input_noise_m > 0:
            goal_n = goal_n + self.config.goal_input_noise_m * torch.randn_like(goal_n) / self.aux_std
        pred = self.head(self._controller_input(batch, goal_n, force=False))  # (B, action_dim)
        target = (batch["action"].float() - self.action_mean) / self.action_std  # (B, action_dim)
        mse = F.mse_loss(pred, target)
        with torch.no_grad():
            l1_m = ((pred - target) * self.action_std).abs().mean()
        return mse, {"mse": mse.detach().item(), "l1_m": l1_m.item()}

    def predict_with_goal(self, batch: dict, code: dict | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(actions (B, action_dim) as predict(), goal head output (B, aux_dim) in metres or None)."""
        pred, aux = self._heads(batch, code=code)
        action = (pred * self.action_std + self.action_mean).clamp(-self.config.action_clip, self.config.action_clip)
        return action, None if aux is None else aux * self.aux_std + self.aux_mean

    @torch.no_grad()
    def predict_goal(self, batch: dict) -> torch.Tensor | None:
        """(B, aux_dim) the goal head's block xy + goal xy in metres, or None without a goal head."""
        _, aux = self._heads(batch)
        return None if aux is None else aux * self.aux_std + self.aux_mean

    def predict(self, batch: dict, code: dict | None = None) -> torch.Tensor:
        """(B, action_dim) actions in metres: un-normalised, clipped to ±config.action_clip.
        code: latent_code(batch["latent"]) when the caller already has it (batch needs no latent then)."""
        pred, _ = self._heads(batch, code=code)                            # (B, action_dim)
        action = pred * self.action_std + self.action_mean
        return action.clamp(-self.config.action_clip, self.config.action_clip)

    @torch.inference_mode()
    def select_action(self, batch: dict, return_goal: bool = False, code: dict | None = None):
        """predict() in eval mode without gradients (what the runner calls); with return_goal,
        (actions, goal head output in metres or None) from the same forward pass."""
        was_training = self.training
        self.eval()
        try:
            return self.predict_with_goal(batch, code) if return_goal else self.predict(batch, code)
        finally:
            self.train(was_training)

    def block_slot_xy(self, rgb: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """(B, S, 2) where the block slots put each block of the 8-block set (normalised table xy,
        the goal head's block units; slot i = sim_bridge.constants.BLOCKS_8[i]). rgb (B, H, W, 3)
        in 0..255 at the input size (or a multiple); latent (B, latent_dim) conditions the encoder.
        Detection was trained on every block under every instruction, so any instruction's
        embedding serves (the planner's object tokens use a fixed one)."""
        if self.slots is None:
            raise ValueError("this policy has no block slots (num_block_slots=0)")
        was_training = self.training
        self.eval()   # no shift augmentation, no latent noise
        try:
            encoded = self.encoder(self._image_input(rgb), self.standardize_latent(latent))  # (B, enc_out)
            return self.slots.to_table(self._slot_keypoints(encoded))      # (B, S, 2)
        finally:
            self.train(was_training)

    def _image_input(self, rgb: torch.Tensor) -> torch.Tensor:
        """rgb (B, fH, fW, 3) in 0..255, f an integer >= 1 -> (B, 3, H, W) in [-0.5, 0.5]."""
        c = self.config
        factor = 1
        if rgb.ndim == 4 and rgb.shape[3] == 3 and rgb.shape[1] % c.image_height == 0 \
                and rgb.shape[1] // c.image_height == rgb.shape[2] / c.image_width:
            factor = rgb.shape[1] // c.image_height
        if factor < 1 or rgb.ndim != 4 or rgb.shape[2] != factor * c.image_width:
            raise ValueError(f"rgb batch has shape {tuple(rgb.shape)}, expected "
                             f"(B, {c.image_height}, {c.image_width}, 3) or an integer multiple of it")
        image = rgb.permute(0, 3, 1, 2).float().div(255.0).sub(0.5)      # (B, 3, fH, fW)
        if factor > 1:
            # Frames stored at a multiple of the input size (e.g. a 160x90 dataset for an 80x45
            # policy): area-average, the same box filter resize_rgb applies at run time.
            image = F.avg_pool2d(image, factor)                            # (B, 3, H, W)
        return image

    def _slot_keypoints(self, encoded: torch.Tensor) -> torch.Tensor:
        """(B, S, 2) image coordinates of the block-slot keypoints (the first S of the encoder's)."""
        k, s = self.config.num_keypoints, self.config.num_block_slots
        return torch.stack([encoded[:, :s], encoded[:, k:k + s]], -1)

    def standardize_latent(self, latent: torch.Tensor) -> torch.Tensor:
        """z in the units FiLM sees (per-dimension standardised over the training instructions)."""
        return (latent.float() - self.latent_mean) / self.latent_std

