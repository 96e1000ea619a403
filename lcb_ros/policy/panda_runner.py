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

    def reset(self) -> None:
        """Nothing to forget: the policy is reactive (the gripper's memory is in the proprioception)."""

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
        action = self.model.select_action(batch)[0].cpu().numpy().astype(np.float32)     # (7,)
        return ActResult(action, False, "ok")


def load_runner(directory: str | Path, **runner_kwargs):
    """PandaPolicyRunner for a panda checkpoint; a clear error for a pushing one."""
    from lcb_ros.policy.configuration_panda_policy import is_panda_checkpoint

    if not is_panda_checkpoint(directory):
        raise ValueError(f"{str(directory)!r} is not a panda policy checkpoint (config.json robot != 'panda'); "
                         f"train one with `lcb train panda-policy`")
    return PandaPolicyRunner.from_pretrained(directory, **runner_kwargs)
