"""policy_node's inputs for `robot:=panda`: six stamped topics -> one PandaPolicyRunner observation.

The sim bridge stamps both camera frames, ee_pose, ee_target, joint_states and gripper/state of one
step with the same sim time; `common.ObservationAssembler` pairs them by stamp, and
`observation(parts)` rebuilds the 15 proprioception values in PROPRIO_FIELDS order
(lcb_msgs_py.panda) and the commanded target (xyz, euler), the same numbers the in-process env
reports (orientation round-trips through the quaternion, < 1e-5 rad).
"""
from __future__ import annotations

from lcb_msgs_py import codecs, panda, topics
from lcb_ros.nodes.common import ObservationAssembler, subscribe_parts

PARTS = ("rgb_static", "rgb_gripper", "pose6", "target6", "arm_joints", "gripper")
STATIC_HW = (200, 200)  # sim_bridge.panda.constants.STATIC_SIZE (not imported: no pybullet here)
GRIPPER_HW = (84, 84)  # sim_bridge.panda.constants.GRIPPER_SIZE


def make_assembler(with_step: bool = False) -> ObservationAssembler:
    return ObservationAssembler(PARTS + (("step",) if with_step else ()))


def observation(parts: dict) -> dict:
    """Assembled parts -> {"rgb_static", "rgb_gripper", "proprio" (15,), "target" (6,), ["step"]}."""
    obs = {"rgb_static": parts["rgb_static"], "rgb_gripper": parts["rgb_gripper"],
           "proprio": panda.proprio_from_parts(parts["pose6"], parts["arm_joints"], parts["gripper"]),
           "target": parts["target6"]}
    if "step" in parts:
        obs["step"] = parts["step"]
    return obs


def subscribe(node, assembler: ObservationAssembler, drops, on_complete=None) -> list:
    """Subscribe to the six per-step topics, feeding `assembler`; malformed messages are dropped."""
    parts = [(topics.IMAGE, "rgb_static", lambda m: codecs.image_from_msg(m, STATIC_HW)),
             (topics.GRIPPER_IMAGE, "rgb_gripper", lambda m: codecs.image_from_msg(m, GRIPPER_HW)),
             (topics.EE_POSE, "pose6", panda.pose6_from_msg),
             (topics.EE_TARGET, "target6", panda.pose6_from_msg),
             (topics.JOINT_STATES, "arm_joints", panda.arm_joints_from_msg),
             (topics.GRIPPER_STATE, "gripper", panda.gripper_state_from_msg)]
    return subscribe_parts(node, assembler, drops, parts, on_complete)
