"""Configuration of the language-conditioned policy π_θ(o_t, z) (Language-Table / LAVA style)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from lcb_ros.policy.checkpoint_io import ConfigFile


def _is_box(value) -> bool:
    """[[x_min, x_max], [y_min, y_max]] of finite numbers (any sequences)."""
    try:
        return len(value) == 2 and all(len(row) == 2 and all(isinstance(v, (int, float)) and math.isfinite(v)
                                                              for v in row) for row in value)
    except TypeError:
        return False


@dataclass
class PolicyConfig(ConfigFile):
    """Sizes and input layout of `PolicyModel`. Saved as config.json next to the weights."""

    # Width and height (pixels) of the camera image the network sees; frames are box-resized to
    # this with lcb_ros.image_ops.resize_rgb (the dataset default 160x90 is half the 320x180 camera).
    image_width: int = 160
    image_height: int = 90
    # Size of the conditioning vector z: 384 = the TextEncoder space (instruction embedding or z_ACT).
    latent_dim: int = 384
    # Size of one action: 2 (Δxy, pushing) now; 7 for the Panda arm (Δpos, Δeuler, gripper).
    action_dim: int = 2
    # Proprioception size: effector_xy + effector_target_xy for pushing (2 + 2).
    state_dim: int = 4
    # Past effector positions fed as displacements (a cheap stand-in for frame history); 0 = none.
    history_length: int = 4
    # Channels of the convolution stages.
    conv_channels: tuple[int, ...] = (16, 32, 64)
    # Stride of each convolution stage (1 or 2). (2, 2, 1) keeps a 40x23 map at 160x90 for the
    # spatial softmax: a block is then 2-3 cells wide, where the all-stride-2 10x6 map of an 80x45
    # input could not place a block to the 4-5 cm the tasks require.
    conv_strides: tuple[int, ...] = (2, 2, 1)
    # Append two pixel-coordinate channels (x, y in [-1, 1]) to the image (CoordConv): where a
    # block is matters as much as what it is.
    coord_channels: bool = True
    # Spatial-softmax keypoints read from the last feature map (x, y per keypoint).
    num_keypoints: int = 32
    # Initial sharpness of the spatial softmax (a learned scale on the keypoint logits). Feature
    # maps after GroupNorm are O(1), so without it each keypoint starts as a near-uniform blur
    # over ~900 cells whose expected position barely moves, and weight growth at lr 1e-3 takes
    # thousands of steps to sharpen it. 0 = no scale (checkpoints from before it existed).
    keypoint_scale: float = 10.0
    # Block slots (lcb_ros/policy/block_slots.py): the first this-many keypoints are trained to
    # sit on the blocks of the 8-block set, and z picks among them. 0 = none; else 8 (<= num_keypoints).
    num_block_slots: int = 8
    # Weight of the slot losses (detection MSE + moved-block choice) against the action MSE.
    slot_weight: float = 1.0
    # Language queries: each is a vector made from z, dotted with every cell of the last feature
    # map; the softmax over cells gives a point and an attended feature. A direct "where is what
    # the instruction names" that FiLM + fixed keypoint maps have to learn indirectly. 0 = none.
    num_queries: int = 0
    # Auxiliary goal head: predicts, from the image and z, the table xy of the block the instruction
    # names and of where it must go (4 values), supervised by the expert's own goal during
    # training and fed to the action head. 0 disables it. Behaviour cloning alone has to discover
    # from the action error which of 8 blocks z refers to; this says it directly.
    aux_dim: int = 4  # 0 or 4
    # Weight of the auxiliary goal loss (normalised MSE) against the action MSE.
    aux_weight: float = 1.0
    # Goal memory: the action head also sees the goal head's prediction made on the frame where
    # the current instruction began (needs aux_dim = 4). "Push the red moon slightly left" names
    # a point relative to where the block *was*; from the current frame alone that point moves
    # with the block and the push never ends.
    goal_memory: bool = True
    # What the action head sees: "features" (image features, block slots, latent projection,
    # proprioception, the goal head's points and the goal memory) or "goal" (a goal-conditioned
    # controller: proprioception and the goal head's points only). Why "goal": a "features" head
    # given the expert's exact points in closed loop does no better than with its own, so control,
    # not perception, limited it (benchmarks/goal_injection.py; docs/architecture.md, "The
    # policy's design").
    action_head_input: str = "features"
    # Training only, "goal" head: probability that a row's head input is the expert's goal (the
    # batch's aux_target) instead of the goal head's prediction. 1.0 = always when known.
    goal_teacher_forcing: float = 0.0
    # Training only: std (metres) of Gaussian noise added to the teacher-forced goal points.
    goal_input_noise_m: float = 0.0
    # Width of the MLP head and of the latent projection.
    hidden_dim: int = 256
    # Layers of the MLP head.
    head_layers: int = 3
    # Random image shift (pixels, each side) during training; 0 disables the augmentation.
    shift_augment_px: int = 4
    # Valid action range after un-normalising: actions are clipped to [-action_clip, action_clip].
    action_clip: float = 0.1
    # "goal" head: [[x_min, x_max], [y_min, y_max]] (metres), or None. The goal point the action
    # head reads (not the block point) is clamped into this box, at run time and in training. Why:
    # an instruction naming a board edge or corner ("... to the top left corner") has its target
    # on the edge, and a policy pushing a block along the edge towards it pushed it off the board,
    # beyond reach (docs/results.md, "Sort"). A box inside the edges keeps the push on the board.
    goal_box: list | None = None
    # Run time only, policies with a goal head: the runner reports `goal_reached` while the goal
    # head's block point is within this distance (metres) of its goal point (after goal_box); 0 =
    # never. The policy keeps acting: a runtime may re-plan on it (EvalConfig.replan_on_goal). Why:
    # demonstrations end when the task succeeds, so between two plans the policy went on pushing a
    # block a sort step had already placed (docs/results.md, "Sort").
    goal_reached_radius: float = 0.0
    # Dropout on the latent before FiLM, so the policy tolerates z_ACT that is not an exact embedding.
    latent_dropout: float = 0.0
    # Gaussian noise (std, in unit-norm latent space) added to z during training, same reason.
    latent_noise_std: float = 0.0
    # Free-form notes on how the stats and weights were made (dataset path, seed).
    notes: dict = field(default_factory=dict)

    def __post_init__(self):
        self.conv_channels = tuple(int(c) for c in self.conv_channels)
        self.conv_strides = tuple(int(c) for c in self.conv_strides)
        for name in ("image_width", "image_height", "latent_dim", "action_dim", "num_keypoints",
                     "hidden_dim", "head_layers"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive int, got {value!r}")
        if self.image_width < 16 or self.image_height < 16:
            raise ValueError(f"image must be at least 16x16, got {self.image_width}x{self.image_height}")
        if self.state_dim < 0:
            raise ValueError(f"state_dim must be >= 0, got {self.state_dim}")
        if self.history_length < 0:
            raise ValueError(f"history_length must be >= 0, got {self.history_length}")
        if not self.conv_channels or min(self.conv_channels) < 1:
            raise ValueError(f"conv_channels must be positive ints, got {self.conv_channels}")
        if len(self.conv_strides) != len(self.conv_channels) or not set(self.conv_strides) <= {1, 2}:
            raise ValueError(f"conv_strides must be one 1 or 2 per conv stage ({len(self.conv_channels)}), "
                             f"got {self.conv_strides}")
        stride = math.prod(self.conv_strides)
        if self.image_width // stride < 2 or self.image_height // stride < 2:
            raise ValueError(f"conv stages of strides {self.conv_strides} shrink {self.image_width}x"
                             f"{self.image_height} below 2x2; use fewer stages or a larger image")
        if not self.keypoint_scale >= 0:
            raise ValueError(f"keypoint_scale must be >= 0, got {self.keypoint_scale!r}")
        if self.num_block_slots not in (0, 8) or self.num_block_slots > self.num_keypoints:
            raise ValueError(f"num_block_slots must be 0 or 8 (the 8-block set) and <= num_keypoints "
                             f"({self.num_keypoints}), got {self.num_block_slots!r}")
        if self.num_block_slots and self.aux_dim != 4:
            raise ValueError(f"block slots need the goal head (aux_dim=4) for their units, got aux_dim={self.aux_dim!r}")
        if self.num_queries < 0:
            raise ValueError(f"num_queries must be >= 0, got {self.num_queries!r}")
        if self.aux_dim not in (0, 4):
            raise ValueError(f"aux_dim must be 0 (no goal head) or 4 (block xy + goal xy), got {self.aux_dim!r}")
        if self.goal_memory and self.aux_dim != 4:
            raise ValueError(f"goal_memory needs the goal head (aux_dim=4), got aux_dim={self.aux_dim!r}")
        if self.action_head_input not in ("features", "goal"):
            raise ValueError(f"action_head_input must be 'features' or 'goal', got {self.action_head_input!r}")
        if self.action_head_input == "goal" and (self.aux_dim != 4 or self.state_dim != 4 or self.goal_memory):
            raise ValueError(f"action_head_input='goal' needs aux_dim=4, state_dim=4 and goal_memory=False, "
                             f"got aux_dim={self.aux_dim!r}, state_dim={self.state_dim!r}, "
                             f"goal_memory={self.goal_memory!r}")
        if not 0.0 <= self.goal_teacher_forcing <= 1.0:
            raise ValueError(f"goal_teacher_forcing must be in [0, 1], got {self.goal_teacher_forcing!r}")
        if not self.goal_input_noise_m >= 0:
            raise ValueError(f"goal_input_noise_m must be >= 0, got {self.goal_input_noise_m!r}")
        if not self.aux_weight >= 0:
            raise ValueError(f"aux_weight must be >= 0, got {self.aux_weight!r}")
        if self.shift_augment_px < 0:
            raise ValueError(f"shift_augment_px must be >= 0, got {self.shift_augment_px}")
        if self.goal_box is not None:
            if not (_is_box(self.goal_box) and all(lo < hi for lo, hi in self.goal_box)):
                raise ValueError(f"goal_box must be [[x_min, x_max], [y_min, y_max]] with min < max, "
                                 f"got {self.goal_box!r}")
            if self.action_head_input != "goal":
                raise ValueError(f"goal_box needs action_head_input='goal', got {self.action_head_input!r}")
            self.goal_box = [[float(lo), float(hi)] for lo, hi in self.goal_box]
        if not (math.isfinite(self.goal_reached_radius) and self.goal_reached_radius >= 0):
            raise ValueError(f"goal_reached_radius must be a finite distance >= 0 (metres), "
                             f"got {self.goal_reached_radius!r}")
        if self.goal_reached_radius and self.aux_dim != 4:
            raise ValueError(f"goal_reached_radius needs the goal head (aux_dim=4), got aux_dim={self.aux_dim!r}")
        self.goal_reached_radius = float(self.goal_reached_radius)
        if not self.action_clip > 0:
            raise ValueError(f"action_clip must be > 0, got {self.action_clip}")
        if not 0.0 <= self.latent_dropout < 1.0:
            raise ValueError(f"latent_dropout must be in [0, 1), got {self.latent_dropout}")
        if self.latent_noise_std < 0:
            raise ValueError(f"latent_noise_std must be >= 0, got {self.latent_noise_std}")

    @classmethod
    def tiny(cls, **overrides) -> "PolicyConfig":
        """A few-thousand-parameter config for tests (still the real architecture)."""
        base = dict(image_width=32, image_height=24, latent_dim=16, history_length=2,
                    conv_channels=(4, 8), conv_strides=(2, 2), num_keypoints=8, hidden_dim=16, head_layers=2,
                    shift_augment_px=1)
        base.update(overrides)
        return cls(**base)

    @classmethod
    def from_dict(cls, d: dict) -> "PolicyConfig":
        cls.check_fields(d)
        if "conv_strides" not in d:
            # Saved before strides were configurable: every stage was stride 2, no coordinate
            # channels, no goal head. Load it as what it was, not as today's defaults.
            d = {**d, "conv_strides": [2] * len(d.get("conv_channels", cls.conv_channels)),
                 "coord_channels": False, "aux_dim": 0, "goal_memory": False, "num_queries": 0,
                 "num_block_slots": 0, "keypoint_scale": 0.0}
        return cls(**d)
