"""The 7-DoF arm's part of the topic contract (`robot:=panda`): topics and validated codecs.

Standard types only. What the sim bridge publishes per control step (30 Hz sim), all stamped with
the step's sim time, and how the policy turns them back into the 15 proprioception values
(sim_bridge.panda.constants.PROPRIO_FIELDS) exactly as the in-process env reports them:

    camera/image_raw          sensor_msgs/Image rgb8 200x200   static camera (the shared IMAGE topic)
    gripper_camera/image_raw  sensor_msgs/Image rgb8 84x84     wrist camera
    joint_states              sensor_msgs/JointState           panda_joint1..7 + both finger joints
    ee_pose                   geometry_msgs/PoseStamped        measured TCP position + orientation
    ee_target                 geometry_msgs/PoseStamped        commanded TCP target
    gripper/state             sensor_msgs/JointState           name [width, command]: metres, ±1
    arm_action                std_msgs/Float32MultiArray       the 7-D action, labelled (below)

The action is a Float32MultiArray with the latent's labelled-layout convention (latent.py): no
standard stamped type carries 6 deltas *and* a gripper command, and splitting them over two topics
could pair a motion with the wrong gripper command:
    layout.dim[0] = {label: "dx,dy,dz,droll,dpitch,dyaw,gripper", size: 7, stride: 7}
    layout.dim[1] = {label: "stamp_ns=<stamp of the observation it answers>", size: 1, stride: 1}
Values are the simulator's units: deltas in [-1, 1] (× 0.02 m, × 0.05 rad), gripper ≥ 0 open.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float32MultiArray, MultiArrayDimension

from lcb_msgs_py.codecs import MalformedMessage, _finite_vector, ns_to_stamp
from lcb_msgs_py.topics import ARM_ACTION, GRIPPER_IMAGE, GRIPPER_STATE, JOINT_STATES, PANDA  # noqa: F401

WORLD_FRAME = "panda_link0"  # robot base = world origin of the Panda tabletop
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
GRIPPER_STATE_NAMES = ("width", "command")
ACTION_LABEL = "dx,dy,dz,droll,dpitch,dyaw,gripper"



# -- orientation (pybullet's conventions, without importing pybullet) -------------------------
def quaternion_from_euler(euler) -> np.ndarray:
    """(roll, pitch, yaw) -> (x, y, z, w), the convention of pybullet.getQuaternionFromEuler."""
    r, p, y = (0.5 * float(a) for a in euler)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


def euler_from_quaternion(q) -> np.ndarray:
    """(x, y, z, w) -> (roll, pitch, yaw), the inverse used by pybullet.getEulerFromQuaternion."""
    x, y, z, w = (float(v) for v in q)
    sin_p = max(-1.0, min(1.0, 2.0 * (w * y - x * z)))
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, math.asin(sin_p), yaw])


# -- poses and joints ---------------------------------------------------------------------------
def pose6_to_msg(pos, euler, stamp_ns: int, frame_id: str = WORLD_FRAME) -> PoseStamped:
    v = _finite_vector(pos, 3, "tcp position")
    qx, qy, qz, qw = quaternion_from_euler(_finite_vector(euler, 3, "tcp euler"))
    msg = PoseStamped()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(a) for a in v)
    msg.pose.orientation.x, msg.pose.orientation.y = float(qx), float(qy)
    msg.pose.orientation.z, msg.pose.orientation.w = float(qz), float(qw)
    return msg


def pose6_from_msg(msg: PoseStamped) -> np.ndarray:
    """PoseStamped -> (6,) float32 xyz + roll pitch yaw; a non-unit quaternion is malformed."""
    p, o = msg.pose.position, msg.pose.orientation
    values = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w], np.float64)
    if not np.all(np.isfinite(values)):
        raise MalformedMessage("pose_not_finite", f"{values.tolist()}")
    if abs(np.linalg.norm(values[3:]) - 1.0) > 1e-3:
        raise MalformedMessage("pose_quaternion", f"orientation norm {np.linalg.norm(values[3:]):.4f} != 1")
    return np.concatenate([values[:3], euler_from_quaternion(values[3:])]).astype(np.float32)


def _joint_msg(names, positions, stamp_ns: int) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in _finite_vector(positions, len(names), "joint positions")]
    return msg


def _joint_values(msg: JointState, names, kind: str) -> np.ndarray:
    lookup = dict(zip(msg.name, msg.position))
    if len(msg.name) != len(msg.position) or any(n not in lookup for n in names):
        raise MalformedMessage(kind, f"need positions for {list(names)}, got names {list(msg.name)} "
                               f"with {len(msg.position)} positions")
    values = np.array([lookup[n] for n in names], np.float32)
    if not np.all(np.isfinite(values)):
        raise MalformedMessage(kind, f"non-finite positions {values.tolist()}")
    return values


def joint_states_to_msg(arm, fingers, stamp_ns: int) -> JointState:
    return _joint_msg(ARM_JOINTS + FINGER_JOINTS, np.concatenate([np.ravel(arm), np.ravel(fingers)]), stamp_ns)


def arm_joints_from_msg(msg: JointState) -> np.ndarray:
    """(7,) float32 arm joint angles (by name, any order)."""
    return _joint_values(msg, ARM_JOINTS, "joint_states")


def gripper_state_to_msg(width: float, command: float, stamp_ns: int) -> JointState:
    return _joint_msg(GRIPPER_STATE_NAMES, [width, command], stamp_ns)


def gripper_state_from_msg(msg: JointState) -> np.ndarray:
    """(2,) float32 [width m, last command ±1]."""
    return _joint_values(msg, GRIPPER_STATE_NAMES, "gripper_state")


def proprio_from_parts(pose6, arm_joints, gripper) -> np.ndarray:
    """(15,) float32 in PROPRIO_FIELDS order from the decoded ee_pose, joint_states and gripper/state."""
    return np.concatenate([pose6, gripper[:1], arm_joints, gripper[1:]]).astype(np.float32)


# -- the 7-D action -----------------------------------------------------------------------------
def arm_action_to_msg(action, stamp_ns: int) -> Float32MultiArray:
    v = _finite_vector(action, 7, "arm action")
    if stamp_ns < 0:
        raise ValueError(f"stamp must be >= 0 ns, got {stamp_ns!r}")
    msg = Float32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=ACTION_LABEL, size=7, stride=7),
                      MultiArrayDimension(label=f"stamp_ns={int(stamp_ns)}", size=1, stride=1)]
    msg.layout.data_offset = 0
    msg.data = v
    return msg


def arm_action_from_msg(msg: Float32MultiArray) -> tuple[int, np.ndarray]:
    """-> (stamp_ns, (7,) float32); the range is the simulator's to clip and count."""
    dims = list(msg.layout.dim)
    if len(dims) != 2 or dims[0].label != ACTION_LABEL or dims[0].size != 7 or len(msg.data) != 7:
        raise MalformedMessage("arm_action_layout", f"expected [{ACTION_LABEL!r} x7, 'stamp_ns=N'], got "
                               f"{[(d.label, d.size) for d in dims]} with {len(msg.data)} values")
    key, _, value = dims[1].label.partition("=")
    if key != "stamp_ns" or not value.isdigit():
        raise MalformedMessage("arm_action_layout", f"second label must be 'stamp_ns=N', got {dims[1].label!r}")
    a = np.asarray(msg.data, np.float32).copy()
    if not np.all(np.isfinite(a)):
        raise MalformedMessage("arm_action_not_finite", f"{a.tolist()}")
    return int(value), a
