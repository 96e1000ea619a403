"""sim_bridge_node: the pybullet pushing simulator as a ROS 2 robot, and the /clock source.

Each control step (0.1 s of sim time) it applies the newest action, steps `PushingEnv`, publishes
the observation (image, effector pose and target, task status, all stamped with the new sim time)
and then /clock, so a subscriber woken by the clock already has the observation of that instant.
Sim time starts at 1 s (0 would read as "no clock yet") and also advances by one step at every
reset, so every observation stamp is unique.

Two scheduling modes:
- free-running (default): a steady-clock timer steps every 0.1 s / real_time_factor of wall
  time; a step with no new action applies zero motion and counts a missed action.
- lockstep: the sim steps only when the action answering the current observation (same stamp)
  arrives, so neither sim time nor the episode can run ahead of a slow policy or planner; used
  with the policy's sync mode for fair comparisons. Sim time stands still while it waits.
Episodes start on `task/start` ('FAMILY [SEED]') or at launch with `autostart`.

`robot:=panda` drives the 7-DoF Panda tabletop instead (sim_bridge/node_panda.py): 30 Hz sim time,
the 7-D action on `arm_action`, both cameras, joint_states, ee pose and gripper state; FAMILY is a
Panda task name or `chain` (a CALVIN 5-task chain from the seed).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from lcb_msgs_py import codecs, latent, status, topics
from lcb_ros.nodes import common
from sim_bridge import constants as C

CONTROL_PERIOD_NS = 1_000_000_000 // C.CONTROL_HZ
SIM_START_NS = 1_000_000_000


def _doc(text):
    return {"doc": text}


@dataclass
class SimBridgeConfig:
    """Parameters of sim_bridge_node."""

    robot: str = field(default="pushing", metadata=_doc(
        "pushing (Language-Table, 2-D actions) or panda (7-DoF arm, CALVIN convention)"))
    real_time_factor: float = field(default=1.0, metadata=_doc(
        "sim seconds per wall second in free-running mode; >1 evaluates faster than real time"))
    lockstep: bool = field(default=False, metadata=_doc(
        "step only when the action for the current observation arrives (sync comparisons)"))
    family: str = field(default="block_to_block", metadata=_doc(
        "task family of the autostart episode (panda: a task name or 'chain'; block_to_block means chain)"))
    seed: int = field(default=0, metadata=_doc("seed of the autostart episode; later seeds count up"))
    autostart: bool = field(default=True, metadata=_doc("start an episode when the node starts"))
    num_blocks: int = field(default=8, metadata=_doc("4 or 8 blocks (the benchmark's sets)"))
    image_width: int = field(default=C.IMAGE_WIDTH, metadata=_doc("camera width in pixels"))
    image_height: int = field(default=C.IMAGE_HEIGHT, metadata=_doc("camera height in pixels"))
    max_steps: int = field(default=C.MAX_EPISODE_STEPS, metadata=_doc("episode step limit"))
    subtask_steps: int = field(default=360, metadata=_doc("panda: step limit of each (chain) subtask, <= 360"))
    diagnostics_period: float = field(default=1.0, metadata=_doc("wall seconds between /diagnostics"))

    def __post_init__(self):
        common.positive_finite("real_time_factor", self.real_time_factor)
        common.positive_finite("diagnostics_period", self.diagnostics_period)
        common.require(self.robot in ("pushing", "panda"), f"robot must be 'pushing' or 'panda', got {self.robot!r}")
        if self.robot == "panda":
            from sim_bridge.node_panda import CHAIN, families

            if self.family == "block_to_block":  # the pushing default: a chain is the panda's episode
                self.family = CHAIN
            common.require(self.family in families(),
                           f"unknown panda family {self.family!r}; valid: {', '.join(families())}")
            common.require(0 < self.subtask_steps <= 360, f"subtask_steps must be in 1..360, got {self.subtask_steps!r}")
        else:
            common.require(self.family in C.FAMILIES,
                           f"unknown family {self.family!r}; valid: {', '.join(C.FAMILIES)}")
        common.require(self.seed >= 0, f"seed must be >= 0, got {self.seed!r}")
        common.require(self.num_blocks in C.BLOCK_SETS,
                       f"num_blocks must be one of {sorted(C.BLOCK_SETS)}, got {self.num_blocks!r}")
        for name in ("image_width", "image_height", "max_steps"):
            common.require(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)!r}")


class SimBridgeNode(Node):
    def __init__(self, config: SimBridgeConfig | None = None, **node_kwargs):
        super().__init__("sim_bridge", **node_kwargs)
        self.config = config or common.declare_config(self, SimBridgeConfig)
        c = self.config
        self.panda = None
        self.period_ns = CONTROL_PERIOD_NS
        if c.robot == "panda":
            from sim_bridge import node_panda

            self.panda = node_panda.PandaIO(self, c, self.on_action)
            self.env = self.panda.env
            self.period_ns = node_panda.CONTROL_PERIOD_NS
            self.families = node_panda.families()
        else:
            from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig  # pybullet: import when needed

            self.env = PushingEnv(PushingEnvConfig(num_blocks=c.num_blocks, image_width=c.image_width,
                                                   image_height=c.image_height, family=c.family,
                                                   max_steps=c.max_steps))
            self.families = C.FAMILIES
        self.drops = common.DropCounter(self.get_logger())
        self.sim_ns = SIM_START_NS
        self.episode = -1
        self.obs_stamp_ns = None       # stamp of the observation the next action should answer
        self.pending_action = None     # (stamp_ns, (2,) array): newest action since the last step
        self.running = False
        self.status = None
        self.next_seed = c.seed
        self.counts = {"steps": 0, "missed_actions": 0, "late_actions": 0, "clipped_actions": 0,
                       "episodes": 0, "reset_failures": 0}
        self.step_rate = common.RateMeter()
        self.step_latency = common.LatencyMeter()

        pub = lambda t: self.create_publisher(t.msg_class(), t.name, topics.qos_for(t))  # noqa: E731
        self.pub_clock, self.pub_info = pub(topics.CLOCK), pub(topics.CAMERA_INFO)
        self.pub_status, self.pub_instruction = pub(topics.TASK_STATUS), pub(topics.INSTRUCTION)
        if self.panda is None:  # the panda publishes its own image / pose topics (node_panda.py)
            self.pub_image = pub(topics.IMAGE)
            self.pub_pose, self.pub_target = pub(topics.EE_POSE), pub(topics.EE_TARGET)
            self.create_subscription(topics.ACTION.msg_class(), topics.ACTION.name, self.on_action,
                                     topics.qos_for(topics.ACTION))
        self.create_subscription(topics.TASK_START.msg_class(), topics.TASK_START.name, self.on_task_start,
                                 topics.qos_for(topics.TASK_START))
        self.timer = None
        if not c.lockstep:
            period_s = self.period_ns * 1e-9 / c.real_time_factor
            self.timer = self.create_timer(period_s, self.on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diagnostics = common.DiagnosticsReporter(self, self.report, c.diagnostics_period)
        self.publish_clock()
        if c.autostart:
            self.start_episode(c.family, c.seed)

    # -- episodes ------------------------------------------------------------------------------
    def on_task_start(self, msg) -> None:
        try:
            family, seed = status.parse_task_start(msg.data, self.families)
        except ValueError as exc:
            self.drops.drop(topics.TASK_START.name, exc)
            return
        self.start_episode(family, self.next_seed if seed is None else seed)

    def start_episode(self, family: str, seed: int) -> bool:
        try:
            obs = self.panda.reset(family, seed) if self.panda else self.env.reset(seed=seed, family=family)
        except (RuntimeError, ValueError) as exc:
            self.counts["reset_failures"] += 1
            self.get_logger().error(f"reset({family!r}, seed={seed}) failed: {exc}")
            return False
        self.next_seed = seed + 1
        self.episode += 1
        self.counts["episodes"] += 1
        self.running = True
        self.pending_action = None
        self.sim_ns += self.period_ns
        info = self.env.task_info
        self.get_logger().info(f"episode {self.episode}: {family} seed {seed}: {info.instruction!r}")
        w, h, fov = self.panda.camera if self.panda else (self.config.image_width, self.config.image_height,
                                                          C.CAMERA_FOV_DEG)
        self.pub_info.publish(codecs.camera_info_msg(w, h, fov, self.sim_ns))
        self.pub_instruction.publish(topics.INSTRUCTION.msg_class()(data=info.instruction))
        self.publish_observation(obs, success=False, done=False, clip_count=0)
        return True

    # -- stepping ------------------------------------------------------------------------------
    def on_action(self, msg) -> None:
        try:
            if self.panda:
                self.pending_action = self.panda.decode_action(msg)
            else:
                self.pending_action = (codecs.stamp_to_ns(msg.header.stamp), codecs.action_from_msg(msg))
        except ValueError as exc:
            self.drops.drop(topics.ARM_ACTION.name if self.panda else topics.ACTION.name, exc)
            return
        if self.config.lockstep and self.running and self.pending_action[0] == self.obs_stamp_ns:
            self.step()

    def on_timer(self) -> None:
        if self.running:
            self.step()
        else:  # between episodes time still flows, so timers and diagnostics elsewhere keep going
            self.sim_ns += self.period_ns
            self.publish_clock()

    def step(self) -> None:
        if self.pending_action is None:
            action = self.panda.idle_action() if self.panda else np.zeros(2, np.float32)
            self.counts["missed_actions"] += 1
        else:
            stamp, action = self.pending_action
            if stamp != self.obs_stamp_ns:
                self.counts["late_actions"] += 1
        self.pending_action = None
        t0 = common.steady_ns()
        if self.panda:
            obs, success, done, info = self.panda.step(action)
        else:
            obs, _reward, done, info = self.env.step(action)
            success = info["success"]
        self.step_latency.add((common.steady_ns() - t0) * 1e-6)
        self.counts["steps"] += 1
        self.counts["clipped_actions"] += int(info["clipped"])
        self.sim_ns += self.period_ns
        self.step_rate.tick(self.sim_ns)
        self.running = not done
        self.publish_observation(obs, success=success, done=done, clip_count=info["clip_count"])

    def publish_observation(self, obs, success: bool, done: bool, clip_count: int) -> None:
        t = self.sim_ns
        info = self.env.task_info
        self.status = status.TaskStatus(
            episode=self.episode, family=info.family, seed=int(info.seed), instruction=obs.instruction,
            low_level_instruction=obs.low_level_instruction, stage=obs.stage, step=int(obs.step),
            success=bool(success), done=bool(done), clip_count=int(clip_count))
        self.obs_stamp_ns = t
        # The status first: a node that reads it before the frame knows the frame's episode
        # (policy_node resets its effector history at a new one) before it answers the frame.
        self.pub_status.publish(status.status_to_msg(self.status, t))
        if self.panda:
            self.panda.publish(obs, t)
        else:
            self.pub_pose.publish(codecs.pose_to_msg(obs.effector_xy, t, z=C.EFFECTOR_BOTTOM_Z))
            self.pub_target.publish(codecs.pose_to_msg(obs.effector_target_xy, t, z=C.EFFECTOR_BOTTOM_Z))
            self.pub_image.publish(codecs.image_to_msg(obs.rgb, t))
        self.publish_clock()

    def publish_clock(self) -> None:
        self.pub_clock.publish(codecs.clock_msg(self.sim_ns))

    # -- diagnostics ---------------------------------------------------------------------------
    def report(self):
        s = self.status
        values = {"sim_time_s": self.sim_ns * 1e-9, "step_rate_hz": self.step_rate.hz(),
                  **self.step_latency.as_values("step"), **self.counts, **self.drops.as_values(),
                  "episode": self.episode, "running": self.running,
                  "instruction_id": latent.instruction_id(s.instruction) if s else "", "robot": self.config.robot,
                  **(self.panda.chain_values() if self.panda else {})}
        if self.config.lockstep and self.running:
            return "ok", f"lockstep: waiting for the action of t={self.obs_stamp_ns * 1e-9:.1f}s", values
        if self.running:
            return "ok", f"episode {self.episode} step {s.step}", values
        return "ok", "idle: publish 'FAMILY [SEED]' on task/start", values

    def close(self) -> None:
        (self.panda or self.env).close()


def main(args=None) -> int:
    return common.run_node(SimBridgeNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
