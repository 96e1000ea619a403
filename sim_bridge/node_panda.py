"""The Panda half of sim_bridge_node (`robot:=panda`): env, chains, and the arm's topics.

`sim_bridge/node.py` keeps the scheduling (free-running / lockstep), time, status and diagnostics;
this class owns what differs for the 7-DoF arm: `PandaEnv`, the 7-D `arm_action` subscription,
and publishing both cameras, `joint_states`, `ee_pose` / `ee_target` (with orientation) and
`gripper/state` (lcb_msgs_py.panda). An episode is one task (`task/start 'open_drawer 3'`) or a
CALVIN chain (`task/start 'chain 3'`: sample_chain(3); each success begins the next subtask from
the current state, the first failure or the fifth success ends the episode).
"""
from __future__ import annotations

import numpy as np

from lcb_msgs_py import codecs, panda, topics
from sim_bridge.panda import constants as PC

CONTROL_PERIOD_NS = 1_000_000_000 // PC.CONTROL_HZ
CHAIN = "chain"


def families() -> tuple:
    from sim_bridge.panda.tasks import TASK_NAMES

    return tuple(TASK_NAMES) + (CHAIN,)


class PandaIO:
    def __init__(self, node, config, on_action):
        from sim_bridge.panda.env import PandaEnv, PandaEnvConfig

        self.node = node
        self.env = PandaEnv(PandaEnvConfig(render=True, max_steps=config.subtask_steps))
        self.chain: list = []            # the chain's tasks ([] for a single-task episode)
        self.results: list = []          # (task, success) of the chain's finished subtasks
        pub = lambda t: node.create_publisher(t.msg_class(), t.name, topics.qos_for(t))  # noqa: E731
        self.pub_static, self.pub_wrist = pub(topics.IMAGE), pub(topics.PANDA[0])
        self.pub_joints, self.pub_gripper = pub(topics.JOINT_STATES), pub(topics.GRIPPER_STATE)
        self.pub_pose, self.pub_target = pub(topics.EE_POSE), pub(topics.EE_TARGET)
        node.create_subscription(topics.ARM_ACTION.msg_class(), topics.ARM_ACTION.name, on_action,
                                 topics.qos_for(topics.ARM_ACTION))

    camera = (PC.STATIC_SIZE, PC.STATIC_SIZE, PC.STATIC_FOV_DEG)  # width, height, vertical FOV

    def decode_action(self, msg) -> tuple[int, np.ndarray]:
        return panda.arm_action_from_msg(msg)

    def idle_action(self) -> np.ndarray:
        """No action arrived: hold (zero motion, the gripper keeps its last command)."""
        action = np.zeros(7, np.float32)
        action[6] = self.env.proprio()[14]
        return action

    def reset(self, family: str, seed: int):
        from sim_bridge.panda.chains import sample_chain

        self.results = []
        if family == CHAIN:
            start, self.chain = sample_chain(seed)
            return self.env.reset(seed=seed, task=self.chain[0], start=start)
        self.chain = []
        return self.env.reset(seed=seed, task=family)

    def step(self, action):
        """env.step, then the chain logic: -> (obs, success of this step's subtask, episode done, info)."""
        obs, _, done, info = self.env.step(action)
        success = bool(info["success"])
        if done:
            self.results.append((self.env.task.name, success))
        if self.chain and success and len(self.results) < len(self.chain):
            obs = self.env.begin_task(self.chain[len(self.results)])
            self.node.pub_instruction.publish(topics.INSTRUCTION.msg_class()(data=obs.instruction))
            done = False
        return obs, success, done, info

    def chain_values(self) -> dict:
        """For /diagnostics: the chain's tasks and how many succeeded in a row so far."""
        from sim_bridge.panda.chain_stats import completed_length

        return {"chain": ",".join(self.chain), "chain_completed": completed_length(ok for _, ok in self.results)}

    def publish(self, obs, stamp_ns: int) -> None:
        p = obs.proprio                                                       # (15,) PROPRIO_FIELDS
        self.pub_pose.publish(panda.pose6_to_msg(p[0:3], p[3:6], stamp_ns))
        self.pub_target.publish(panda.pose6_to_msg(self.env.target_pos, self.env.target_euler, stamp_ns))
        # the fingers are mimic-driven to the same opening: each is half the measured width
        self.pub_joints.publish(panda.joint_states_to_msg(p[7:14], (p[6] / 2, p[6] / 2), stamp_ns))
        self.pub_gripper.publish(panda.gripper_state_to_msg(p[6], p[14], stamp_ns))
        self.pub_wrist.publish(codecs.image_to_msg(obs.rgb_gripper, stamp_ns, frame_id="gripper_camera_optical"))
        self.pub_static.publish(codecs.image_to_msg(obs.rgb_static, stamp_ns))

    def close(self) -> None:
        self.env.close()

