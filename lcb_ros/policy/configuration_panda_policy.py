"""Configuration of the 7-DoF Panda policy π_θ(o_t, z) (CALVIN convention; see modeling_panda_policy.py)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from lcb_ros.policy.checkpoint_io import CONFIG_NAME, ConfigFile
from lcb_ros.policy.configuration_policy import PolicyConfig

ROBOT = "panda"


@dataclass
class PandaPolicyConfig(ConfigFile):
    """Sizes and input layout of `PandaPolicyModel`. Saved as config.json next to the weights."""

    # Side (pixels) of the static camera image the network sees. The dataset stores 100 px (the
    # simulator renders 200); 50 is one 2x box-average of the stored frames.
    static_size: int = 50
    # Side (pixels) of the wrist camera image the network sees (the camera renders 84).
    gripper_size: int = 42
    # Size of the conditioning vector z: 384 = the TextEncoder space (instruction embedding or z_ACT).
    latent_dim: int = 384
    # Proprioception: sim_bridge.panda.constants.PROPRIO_FIELDS (tcp xyz, euler, width, 7 joints,
    # last gripper command).
    proprio_dim: int = 15
    # Also feed the commanded TCP target minus the measured pose (6 values: position, wrapped
    # euler; from the observation's `target`), standardised with dataset stats. The action moves
    # the *target*, which the arm lags by up to 3 cm while moving (more when blocked), and the
    # expert's action depends on it: without it the policy must guess the controller's state.
    # False = the 15 proprioception values only (checkpoints before this field).
    target_input: bool = False
    # Predict the expert's current waypoint (the TCP goal x, y, z, yaw of the phase it is in; recorded
    # in the data as a privileged target) from the camera and proprioception features, trained with
    # MSE, and feed the prediction minus the measured TCP pose to the action head. Behaviour cloning
    # alone localises the named block to 1-3 cm; this asks the encoders *where* to go, as the
    # pushing policy's goal head does. False = checkpoints before this field.
    waypoint_head: bool = False
    # Weight of the waypoint MSE (standardised units) next to the action loss.
    waypoint_loss_weight: float = 1.0
    # Weight of an auxiliary cross-entropy that names the task (one of num_tasks) from the latent
    # pathway's features. The text embeddings of the arm's tasks are close (stack red on blue and
    # stack blue on red: cosine 0.997), and behaviour cloning alone did not learn to tell such pairs
    # apart (benchmarks/panda_policy_diagnosis.py); the classifier makes the latent features do it.
    # 0 = off (checkpoints before this field).
    task_loss_weight: float = 0.0
    # Number of task classes (sim_bridge.panda.tasks.TASK_NAMES) when task_loss_weight > 0.
    num_tasks: int = 32
    # Actions predicted per step (an action chunk: this step's and the next chunk - 1 of the same
    # episode, trained together). The runner executes a temporal ensemble of the chunks that cover
    # the current step, the usual remedy for behaviour cloning's compounding error. 1 = one action
    # (checkpoints before this field).
    action_chunk: int = 1
    # Ensemble weights exp(-decay * i), i = 0 for the oldest chunk covering the step.
    chunk_ensemble_decay: float = 0.1
    # Continuous action components: Δposition (3) and Δeuler (3), each in [-1, 1].
    continuous_dim: int = 6
    # Channels of each camera's conv stages; each stage halves the resolution (stride 2).
    conv_channels: tuple[int, ...] = (16, 32, 64)
    # Spatial-softmax keypoints per camera.
    num_keypoints: int = 16
    # Initial sharpness of each camera's spatial softmax, learned (as the pushing policy's
    # keypoint_scale); 0 = a fixed softmax of the raw map (checkpoints before this field).
    keypoint_scale: float = 0.0
    # Two pixel-coordinate channels on each camera's input (as the pushing policy's).
    coord_channels: bool = False
    # Width of the MLP head and of the latent projection.
    hidden_dim: int = 256
    # Layers of the MLP head.
    head_layers: int = 3
    # Random image shift (pixels, each side) during training; 0 disables it.
    shift_augment_px: int = 3
    # Weight of the gripper's binary cross-entropy next to the continuous MSE.
    gripper_loss_weight: float = 0.5
    # Dropout on the latent before FiLM, so the policy tolerates z_ACT that is not an exact embedding.
    latent_dropout: float = 0.0
    # Gaussian noise (std, in standardised latent units) added to z during training, same reason.
    latent_noise_std: float = 0.0
    # Always "panda": lets a loader refuse a pushing checkpoint (and the reverse) by name.
    robot: str = ROBOT
    # Free-form notes on how the stats and weights were made (dataset path, seed).
    notes: dict = field(default_factory=dict)

    def __post_init__(self):
        self.conv_channels = tuple(int(c) for c in self.conv_channels)
        for name in ("static_size", "gripper_size", "latent_dim", "proprio_dim", "continuous_dim",
                     "num_keypoints", "hidden_dim", "head_layers", "num_tasks", "action_chunk"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.continuous_dim != 6:
            raise ValueError(f"continuous_dim must be 6 (Δpos xyz, Δeuler xyz), got {self.continuous_dim!r}")
        if self.robot != ROBOT:
            raise ValueError(f"robot must be {ROBOT!r} for a PandaPolicyConfig, got {self.robot!r}")
        for name in ("shift_augment_px",):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.chunk_ensemble_decay >= 0:
            raise ValueError(f"chunk_ensemble_decay must be >= 0, got {self.chunk_ensemble_decay!r}")
        if not self.task_loss_weight >= 0:
            raise ValueError(f"task_loss_weight must be >= 0, got {self.task_loss_weight!r}")
        if not self.waypoint_loss_weight >= 0:
            raise ValueError(f"waypoint_loss_weight must be >= 0, got {self.waypoint_loss_weight!r}")
        if not self.gripper_loss_weight >= 0:
            raise ValueError(f"gripper_loss_weight must be >= 0, got {self.gripper_loss_weight!r}")
        if not 0.0 <= self.latent_dropout < 1.0:
            raise ValueError(f"latent_dropout must be in [0, 1), got {self.latent_dropout!r}")
        if self.keypoint_scale < 0:
            raise ValueError(f"keypoint_scale must be >= 0, got {self.keypoint_scale!r}")
        if self.latent_noise_std < 0:
            raise ValueError(f"latent_noise_std must be >= 0, got {self.latent_noise_std!r}")
        # Both encoders must keep at least 2x2 feature maps (validated by PolicyConfig).
        self.encoder_config(self.static_size)
        self.encoder_config(self.gripper_size)

    @property
    def action_dim(self) -> int:
        return self.continuous_dim + 1  # + gripper

    def encoder_config(self, size: int) -> PolicyConfig:
        """The pushing PolicyConfig that sizes one camera's FiLMEncoder (the shared building block)."""
        return PolicyConfig(image_width=size, image_height=size, latent_dim=self.latent_dim,
                            conv_channels=self.conv_channels, conv_strides=(2,) * len(self.conv_channels),
                            coord_channels=self.coord_channels, aux_dim=0, goal_memory=False, num_queries=0,
                            num_block_slots=0, keypoint_scale=self.keypoint_scale, num_keypoints=self.num_keypoints,
                            hidden_dim=self.hidden_dim, head_layers=self.head_layers)

    @classmethod
    def tiny(cls, **overrides) -> "PandaPolicyConfig":
        """A few-thousand-parameter config for tests (still the real architecture)."""
        base = dict(static_size=24, gripper_size=16, latent_dim=16, conv_channels=(4, 8), num_keypoints=4,
                    hidden_dim=16, head_layers=2, shift_augment_px=1)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def from_dict(cls, d: dict) -> "PandaPolicyConfig":
        if d.get("robot") != ROBOT:
            raise ValueError(f"not a panda policy config (robot={d.get('robot')!r}); "
                             f"load pushing checkpoints with PolicyModel")
        cls.check_fields(d)
        return cls(**d)


def is_panda_checkpoint(directory: str | Path) -> bool:
    """True when `directory/config.json` is a panda policy config (used to pick the runner)."""
    path = Path(directory) / CONFIG_NAME
    return path.exists() and json.loads(path.read_text()).get("robot") == ROBOT
