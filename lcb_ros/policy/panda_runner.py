"""PandaPolicyRunner: one Panda observation + the newest latent -> one safe 7-D action.

The same contract and hold rules as `PolicyRunner` (runner.py): no latent, a latent older than
`latent_timeout`, or a non-finite one -> hold. For the arm a hold is zero motion (Δpose = 0) and
the gripper *keeps its last command*: opening the hand because the planner is slow would drop a
held block. The last command is read from the observation's proprioception
(`last_gripper_action`, the simulator's own record), so a restarted policy node holds correctly
from its first step.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lcb_ros.image_ops import resize_rgb
from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
from lcb_ros.policy.runner import ActResult, LatentRunner, PolicyRunnerConfig, _get

LAST_GRIPPER_INDEX = 14  # sim_bridge.panda.constants.PROPRIO_FIELDS.index("last_gripper_action")


def hold_action(proprio: np.ndarray) -> np.ndarray:
    """(7,) zero motion with the gripper command of the previous step (±1)."""
    action = np.zeros(7, np.float32)
    action[6] = 1.0 if proprio[LAST_GRIPPER_INDEX] >= 0 else -1.0
    return action


class PandaPolicyRunner(LatentRunner):
    """Stateful wrapper (same API as PolicyRunner): `reset()`, then `act(obs, latent, latent_age)`."""

    model_class = PandaPolicyModel

    def __init__(self, model: PandaPolicyModel, config: PolicyRunnerConfig | None = None):
        super().__init__(model, config)
        self.policy_config: PandaPolicyConfig = model.config
        self._chunks: list = []  # (k, 7) predictions of the last k acting steps, oldest first
        self._chunk_latent: np.ndarray | None = None  # standardised latent the stored chunks answered
        # the latent standardisation as numpy, once (the ensemble's instruction check runs every step)
        self._latent_mean = model.latent_mean.cpu().numpy()
        self._latent_std = model.latent_std.cpu().numpy()

    def reset(self) -> None:
        """Forget the action chunks of the last steps (policies with action_chunk > 1; otherwise the
        policy is reactive: the gripper's memory is in the proprioception)."""
        self._chunks, self._chunk_latent = [], None

    def _new_instruction(self, z: np.ndarray) -> bool:
        """Is z another instruction than the stored chunks answered? Same rule as the pushing
        runner's goal memory: cosine of the standardised latents below config.reanchor_cosine (a
        re-plan of the same instruction stays above it). A chain's next subtask arrives as a new
        latent without an episode reset (through ROS too), and must not inherit the last chunks."""
        zs = (z - self._latent_mean) / self._latent_std
        before, self._chunk_latent = self._chunk_latent, zs
        if before is None:
            return False
        cosine = float(zs @ before / (np.linalg.norm(zs) * np.linalg.norm(before) + 1e-12))
        return cosine < self.config.reanchor_cosine

    def _ensemble(self, chunk: np.ndarray) -> np.ndarray:
        """Temporal ensemble: every stored chunk's prediction for this step, weighted exp(-decay * i)
        with i = 0 for the oldest; the gripper takes the sign of the weighted vote."""
        k = self.policy_config.action_chunk
        self._chunks = (self._chunks + [chunk])[-k:]
        # the chunk made j steps ago predicted this step at its index j
        preds = np.stack([c[len(self._chunks) - 1 - i] for i, c in enumerate(self._chunks)])  # (m, 7) oldest first
        w = np.exp(-self.policy_config.chunk_ensemble_decay * np.arange(len(preds)))[:, None]
        action = (w * preds).sum(0) / w.sum()
        action[6] = 1.0 if action[6] >= 0 else -1.0
        return action.astype(np.float32)

    def _image(self, obs, key: str, size: int) -> np.ndarray:
        rgb = np.asarray(_get(obs, key))
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8 or rgb.shape[0] != rgb.shape[1]:
            raise ValueError(f"obs {key} must be a square (S, S, 3) uint8 image, got shape {rgb.shape} "
                             f"dtype {rgb.dtype}")
        return resize_rgb(rgb, size, size)

    def _proprio(self, obs) -> np.ndarray:
        proprio = np.asarray(_get(obs, "proprio"), np.float32).reshape(-1)
        if proprio.shape != (self.policy_config.proprio_dim,) or not np.all(np.isfinite(proprio)):
            raise ValueError(f"obs proprio must be {self.policy_config.proprio_dim} finite numbers, "
                             f"got {np.asarray(_get(obs, 'proprio')).tolist()!r}")
        return proprio

    def _target(self, obs) -> np.ndarray:
        target = _get(obs, "target")
        if target is None:
            raise ValueError("this policy reads the commanded TCP target (config.target_input), but the "
                             "observation's target is None")
        target = np.asarray(target, np.float32).reshape(-1)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise ValueError(f"obs target must be 6 finite numbers (xyz, euler), got {target.tolist()!r}")
        return target

    def act(self, obs, latent, latent_age: float | None = None) -> ActResult:
        """One control step. obs: PandaObservation or dict with rgb_static, rgb_gripper, proprio (and
        target, the commanded TCP pose, for policies with config.target_input).

        latent: (latent_dim,) array or None; latent_age: seconds since the latent's evidence (None =
        fresh). Missing/stale/non-finite latent -> hold (zero motion, gripper unchanged).
        """
        c = self.policy_config
        proprio = self._proprio(obs)
        static = self._image(obs, "rgb_static", c.static_size)
        wrist = self._image(obs, "rgb_gripper", c.gripper_size)
        z, reason = self.usable_latent(latent, latent_age)
        if z is None:
            self._chunks, self._chunk_latent = [], None   # a hold breaks the sequence the chunks predicted
            return ActResult(hold_action(proprio), True, reason)
        dev = self.config.device
        batch = {
            "rgb_static": torch.from_numpy(np.array(static, copy=True))[None].to(dev),   # (1, S, S, 3)
            "rgb_gripper": torch.from_numpy(np.array(wrist, copy=True))[None].to(dev),   # (1, G, G, 3)
            "proprio": torch.from_numpy(proprio)[None].to(dev),                           # (1, 15)
            "latent": torch.from_numpy(z)[None].to(dev),                                  # (1, D)
        }
        if c.target_input:
            batch["target"] = torch.from_numpy(self._target(obs))[None].to(dev)           # (1, 6)
        if c.action_chunk == 1:
            action = self.model.select_action(batch)[0].cpu().numpy().astype(np.float32)  # (7,)
            return ActResult(action, False, "ok")
        chunk = self.model.select_action(batch, chunk=True)[0].cpu().numpy()             # (k, 7)
        if self._new_instruction(z):
            self._chunks = []
        return ActResult(self._ensemble(chunk), False, "ok")


def load_runner(directory: str | Path, **runner_kwargs):
    """PandaPolicyRunner for a panda checkpoint; a clear error for a pushing one."""
    from lcb_ros.policy.configuration_panda_policy import is_panda_checkpoint

    if not is_panda_checkpoint(directory):
        raise ValueError(f"{str(directory)!r} is not a panda policy checkpoint (config.json robot != 'panda'); "
                         f"train one with `lcb train panda-policy`")
    return PandaPolicyRunner.from_pretrained(directory, **runner_kwargs)
