"""Topic names and message types of the lcb_ros runtime, in one table.

Names are relative, so `--ros-args -r __ns:=/robot1` or per-topic remapping moves a whole robot;
only /clock and /diagnostics are absolute, because ROS tools look for them there. Only standard
message types are used (a custom .msg needs a CMake package, which pip cannot build).
This module imports nothing from ROS, so tools can read the table without rclpy.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Topic:
    """One entry of the topic contract."""

    name: str          # relative unless ROS convention makes it absolute
    type_name: str     # ROS 2 type, "pkg/msg/Type"
    qos: str           # a profile name from lcb_msgs_py.qos.PROFILES ("LATENT" = qos.latent_qos())
    publisher: str     # node that publishes it
    subscribers: str   # nodes that subscribe
    rate: str          # nominal rate, for docs
    doc: str           # what is on it

    def msg_class(self):
        """The Python message class (imports rclpy's generated interfaces lazily)."""
        pkg, _, type_ = self.type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), type_)


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", "CLOCK", "sim_bridge_node", "all (use_sim_time)",
              "every sim step", "sim time; advances by control_period per step")
IMAGE = Topic("camera/image_raw", "sensor_msgs/msg/Image", "SENSOR", "sim_bridge_node",
              "policy_node, planner_node, recorder", "10 Hz sim", "rgb8 frame, stamped with its sim time")
CAMERA_INFO = Topic("camera/camera_info", "sensor_msgs/msg/CameraInfo", "LATCHED", "sim_bridge_node",
                    "recorder, tools", "once per episode", "pinhole intrinsics of the static camera")
EE_POSE = Topic("ee_pose", "geometry_msgs/msg/PoseStamped", "STATE", "sim_bridge_node",
                "policy_node, recorder", "10 Hz sim", "measured effector pose (board frame)")
EE_TARGET = Topic("ee_target", "geometry_msgs/msg/PoseStamped", "STATE", "sim_bridge_node",
                  "policy_node, recorder", "10 Hz sim", "commanded effector target pose")
TASK_STATUS = Topic("task/status", "diagnostic_msgs/msg/DiagnosticArray", "STATE", "sim_bridge_node",
                    "planner_node, policy_node, recorder", "10 Hz sim",
                    "episode id, family, seed, instruction, sub-goal, stage, step, success, done")
TASK_START = Topic("task/start", "std_msgs/msg/String", "COMMAND", "user / lcb demo",
                   "sim_bridge_node", "on demand", "'FAMILY [SEED]': reset and start an episode")
INSTRUCTION = Topic("instruction", "std_msgs/msg/String", "LATCHED", "sim_bridge_node (or a user)",
                    "planner_node, policy_node", "on change", "the request the planner answers")
ACTION = Topic("action", "geometry_msgs/msg/Vector3Stamped", "STATE", "policy_node", "sim_bridge_node",
               "10 Hz", "delta xy in metres per step (z = 0); stamp = the observation it answers")
LATENT = Topic("planner/act_latent", "std_msgs/msg/Float32MultiArray", "LATENT", "planner_node",
               "policy_node, recorder", "every 40 steps",
               "z_ACT; layout labels carry its stamp, instruction id, episode and sequence number")
GOAL_REACHED = Topic("policy/goal_reached", "std_msgs/msg/Header", "COMMAND", "policy_node",
                     "planner_node (replan_on_goal), recorder", "on each arrival",
                     "the policy's goal head first sees its block at the goal; stamp = that observation, "
                     "frame_id = 'latent_seq=N' of the latent it acted on (codec: lcb_msgs_py.latent)")
REPLY = Topic("planner/reply", "std_msgs/msg/String", "LATCHED", "planner_node", "recorder, people",
              "every plan", "the planner's reply text (what it is thinking)")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "STATE", "every node",
                    "tools", "1 Hz", "rates, inference latency, latent age, dropped-message counters")

ALL = (CLOCK, IMAGE, CAMERA_INFO, EE_POSE, EE_TARGET, TASK_STATUS, TASK_START, INSTRUCTION, ACTION,
       LATENT, GOAL_REACHED, REPLY, DIAGNOSTICS)
# What an episode bag holds: everything an episode is made of (diagnostics are about the runtime).
RECORDED = tuple(t for t in ALL if t is not DIAGNOSTICS)
GRIPPER_IMAGE = Topic("gripper_camera/image_raw", "sensor_msgs/msg/Image", "SENSOR", "sim_bridge_node (panda)",
                      "policy_node, recorder", "30 Hz sim", "rgb8 wrist camera frame, stamped with its sim time")
JOINT_STATES = Topic("joint_states", "sensor_msgs/msg/JointState", "STATE", "sim_bridge_node (panda)",
                     "policy_node, recorder", "30 Hz sim", "7 arm joint angles + 2 finger joints (rad, m)")
GRIPPER_STATE = Topic("gripper/state", "sensor_msgs/msg/JointState", "STATE", "sim_bridge_node (panda)",
                      "policy_node, recorder", "30 Hz sim", "name [width, command]: finger gap (m), last command ±1")
ARM_ACTION = Topic("arm_action", "std_msgs/msg/Float32MultiArray", "STATE", "policy_node (panda)",
                   "sim_bridge_node (panda)", "30 Hz", "7-D action, labelled layout with the observation stamp")
# The 7-DoF arm (robot:=panda) adds these; the shared ones (camera/image_raw = static camera,
# ee_pose, ee_target, task/*, instruction, planner/*) keep their names. Codecs: lcb_msgs_py.panda.
PANDA = (GRIPPER_IMAGE, JOINT_STATES, GRIPPER_STATE, ARM_ACTION)
# What a panda episode bag holds (pass as the recorder's `topics`); `action` is the pushing one.
PANDA_RECORDED = tuple(x for x in ALL if x not in (DIAGNOSTICS, ACTION)) + PANDA
BY_NAME = {t.name: t for t in ALL + PANDA}


def lookup(name: str) -> Topic | None:
    """The contract's entry for a topic name given as the table spells it or with a leading '/'
    ('/task/start'), or None for a topic outside the contract."""
    return BY_NAME.get(name) or BY_NAME.get(name.lstrip("/"))


def qos_for(topic: Topic, latent_deadline_s: float | None = None):
    """The QoSProfile of `topic` (imports rclpy)."""
    from lcb_msgs_py import qos

    if topic.qos == "LATENT":
        if latent_deadline_s is None:
            return qos.latent_qos()
        return qos.latent_qos(latent_deadline_s)
    return qos.by_name(topic.qos)
