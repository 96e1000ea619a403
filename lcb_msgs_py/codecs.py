"""Validated codecs between numpy arrays and the standard messages of the topic contract.

Every decoder checks what a subscriber relies on (shape, dtype, finiteness, image encoding and
size) and raises `MalformedMessage` (a ValueError) whose `kind` names the defect, so nodes can
count and log each kind once. Encoders validate too: a node must never publish a NaN.
The latent and task-status codecs live in `latent.py` and `status.py`.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image

IMAGE_ENCODING = "rgb8"
BOARD_FRAME = "board"          # world frame of the table (pybullet world, metres)
CAMERA_FRAME = "camera_optical"


class MalformedMessage(ValueError):
    """A message that violates the contract; `kind` is a short stable name for counting."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


def as_numpy(x) -> np.ndarray:
    """numpy view of a numpy array or torch tensor (no torch import needed)."""
    if hasattr(x, "detach"):  # torch.Tensor
        x = x.detach().cpu().numpy()
    return np.asarray(x)


# -- time ------------------------------------------------------------------------------------
def ns_to_stamp(ns: int) -> Time:
    if ns < 0:
        raise ValueError(f"stamp must be >= 0 ns, got {ns!r}")
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def clock_msg(ns: int) -> Clock:
    return Clock(clock=ns_to_stamp(ns))


# -- images ----------------------------------------------------------------------------------
def image_to_msg(rgb, stamp_ns: int, frame_id: str = CAMERA_FRAME) -> Image:
    """(H, W, 3) uint8 RGB -> sensor_msgs/Image rgb8."""
    rgb = as_numpy(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 image, got shape {rgb.shape} dtype {rgb.dtype}")
    msg = Image()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = int(rgb.shape[0]), int(rgb.shape[1])
    msg.encoding = IMAGE_ENCODING
    msg.is_bigendian = 0
    msg.step = msg.width * 3
    msg.data = np.ascontiguousarray(rgb).tobytes()
    return msg


def image_from_msg(msg: Image, expected_hw: tuple[int, int] | None = None) -> np.ndarray:
    """sensor_msgs/Image -> (H, W, 3) uint8 (a read-only view of the message buffer)."""
    if msg.encoding != IMAGE_ENCODING:
        raise MalformedMessage("image_encoding", f"expected {IMAGE_ENCODING!r}, got {msg.encoding!r}")
    h, w = int(msg.height), int(msg.width)
    if expected_hw is not None and (h, w) != tuple(expected_hw):
        raise MalformedMessage("image_size", f"expected {expected_hw[1]}x{expected_hw[0]}, got {w}x{h}")
    if h <= 0 or w <= 0 or msg.step != w * 3 or len(msg.data) != h * w * 3:
        raise MalformedMessage(
            "image_size", f"{w}x{h} rgb8 needs step {w * 3} and {h * w * 3} bytes, "
            f"got step {msg.step} and {len(msg.data)} bytes")
    return np.frombuffer(msg.data, dtype=np.uint8).reshape(h, w, 3)  # (H, W, 3)


def camera_info_msg(width: int, height: int, fov_y_deg: float, stamp_ns: int,
                    frame_id: str = CAMERA_FRAME) -> CameraInfo:
    """Ideal pinhole intrinsics (square pixels, centred principal point, no distortion)."""
    if width <= 0 or height <= 0:
        raise ValueError(f"camera size must be positive, got {width}x{height}")
    if not 0.0 < fov_y_deg < 180.0:
        raise ValueError(f"vertical field of view must be in (0, 180) degrees, got {fov_y_deg!r}")
    f = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2.0)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    msg = CameraInfo()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


# -- effector pose ---------------------------------------------------------------------------
def _finite_vector(x, dim: int, what: str) -> np.ndarray:
    v = as_numpy(x).astype(np.float32, copy=False).reshape(-1)
    if v.shape != (dim,):
        raise ValueError(f"{what} must have {dim} values, got shape {as_numpy(x).shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what} must be finite, got {v.tolist()}")
    return v


def pose_to_msg(xy, stamp_ns: int, z: float = 0.0, frame_id: str = BOARD_FRAME) -> PoseStamped:
    """Effector xy (2,) -> PoseStamped; the effector points straight down (identity orientation
    of the pushing stand-in: the cylinder's yaw is irrelevant)."""
    v = _finite_vector(xy, 2, "effector xy")
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(v[0]), float(v[1]), float(z)
    msg.pose.orientation.w = 1.0
    return msg


def pose_from_msg(msg: PoseStamped) -> np.ndarray:
    """PoseStamped -> effector xy (2,) float32."""
    p = msg.pose.position
    xy = np.array([p.x, p.y], dtype=np.float32)
    if not (np.all(np.isfinite(xy)) and math.isfinite(p.z)):
        raise MalformedMessage("pose_not_finite", f"position ({p.x}, {p.y}, {p.z})")
    return xy


# -- action ----------------------------------------------------------------------------------
def action_to_msg(action, stamp_ns: int, frame_id: str = BOARD_FRAME) -> Vector3Stamped:
    """Delta xy (2,) in metres per step -> Vector3Stamped (z = 0).

    `stamp_ns` is the stamp of the observation the action answers, not the publish time: the
    sim bridge (and tests) can tell which observation an action followed, and lockstep mode
    steps only on the action for the current observation.
    """
    v = _finite_vector(action, 2, "action")
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.vector.x, msg.vector.y, msg.vector.z = float(v[0]), float(v[1]), 0.0
    return msg


def action_from_msg(msg: Vector3Stamped) -> np.ndarray:
    """Vector3Stamped -> (2,) float32; only finiteness is checked here, the range is the
    simulator's to clip and count."""
    a = np.array([msg.vector.x, msg.vector.y], dtype=np.float32)
    if not (np.all(np.isfinite(a)) and math.isfinite(msg.vector.z)):
        raise MalformedMessage("action_not_finite", f"({msg.vector.x}, {msg.vector.y}, {msg.vector.z})")
    if msg.vector.z != 0.0:
        raise MalformedMessage("action_z", f"pushing actions are planar, got z = {msg.vector.z}")
    return a
