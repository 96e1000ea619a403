"""policy_node: the fast loop. Newest observation + newest latent -> PolicyRunner.act -> action.

Async mode (default): a timer at `rate_hz` of ROS time acts once per new observation, with the
newest latent; it never waits for the planner. A tick that finds no new observation stays due and
acts on the next one the moment it is complete: the camera and the timer tick at the same instants
of sim time, and the executor may run the timer before the frame's callbacks, which would
otherwise drop that frame's action. No latent, a latent older than `latent_timeout`
(ROS time since the image it was planned from) or one planned for another instruction gives a
safe hold (zero motion), reported on /diagnostics. The latent topic is transient-local, so a
restarted planner's (or a restarted policy's) newest latent is picked up at once.
With a policy whose goal_reached_radius is set, the step its goal head first sees the block at the
goal is sent on policy/goal_reached (a planner with replan_on_goal plans again then).

Sync mode (`sync_every` = k > 0, with the sim bridge in lockstep): the policy acts on each new
observation as it arrives; at every k-th step it waits until a latent planned from that very
observation (stamp >= the observation's) arrives. The sim waits for the action, so the planner
is effectively run synchronously every k steps: the fair-comparison setting of the paper.

`robot:=panda`: the 7-DoF policy (PandaPolicyRunner) on both cameras + joint_states, ee_pose and
gripper/state (lcb_ros/nodes/panda_observation.py), publishing `arm_action` (lcb_msgs_py.panda).
A hold is zero motion with the gripper's last command. The planner side is unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node

from lcb_msgs_py import codecs, latent, qos, status, topics
from lcb_ros.nodes import common

# why an action was a hold: the runner's reasons plus the node's own "other_instruction"
HOLD_REASONS = ("no_latent", "stale_latent", "other_instruction", "non_finite_latent")


@dataclass
class PolicyNodeConfig:
    """Parameters of policy_node."""

    robot: str = field(default="pushing", metadata={"doc": "pushing (2-D action) or panda (7-DoF arm_action)"})
    checkpoint: str = field(default="", metadata={"doc": "policy checkpoint dir; '' = the shipped default "
                                                         "(panda: lcb_ros/checkpoints/panda/policy)"})
    rate_hz: float = field(default=10.0, metadata={"doc": "control rate in ROS time (async mode)"})
    latent_timeout: float = field(default=10.0, metadata={
        "doc": "ROS seconds after which a latent is stale and the policy holds"})
    sync_every: int = field(default=0, metadata={
        "doc": "0 = async; k > 0 = wait for a latent planned from every k-th observation"})
    latent_deadline: float = field(default=qos.DEFAULT_LATENT_DEADLINE_S, metadata={
        "doc": "wall seconds of planner silence reported as a missed deadline (0 = off)"})
    image_width: int = field(default=320, metadata={"doc": "expected camera width (others are dropped)"})
    image_height: int = field(default=180, metadata={"doc": "expected camera height"})
    num_threads: int = field(default=1, metadata={"doc": "torch threads for inference"})
    trace: bool = field(default=True, metadata={
        "doc": "pushing: run the network as a frozen TorchScript trace (same actions to float rounding, "
               "less time per step: benchmarks/policy_latency.py); false = eager. The Panda policy "
               "always runs eager"})
    diagnostics_period: float = field(default=1.0, metadata={"doc": "wall seconds between /diagnostics"})

    def __post_init__(self):
        common.require(self.robot in ("pushing", "panda"), f"robot must be 'pushing' or 'panda', got {self.robot!r}")
        for name in ("rate_hz", "latent_timeout", "diagnostics_period"):
            common.positive_finite(name, getattr(self, name))
        common.require(self.sync_every >= 0, f"sync_every must be >= 0, got {self.sync_every!r}")
        common.require(self.latent_deadline >= 0, f"latent_deadline must be >= 0, got {self.latent_deadline!r}")
        for name in ("image_width", "image_height"):
            common.require(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)!r}")
        common.require(self.num_threads >= 0, f"num_threads must be >= 0, got {self.num_threads!r}")


def load_runner(config: PolicyNodeConfig):
    from lcb_ros.policy import DEFAULT_CHECKPOINT, PolicyRunner

    if config.robot == "panda":
        from lcb_ros.evaluation.chains import PANDA_CHECKPOINT
        from lcb_ros.policy.panda_runner import load_runner as load_panda

        return load_panda(config.checkpoint or PANDA_CHECKPOINT / "policy",
                          latent_timeout=config.latent_timeout, num_threads=config.num_threads)

    return PolicyRunner.from_pretrained(config.checkpoint or DEFAULT_CHECKPOINT, latent_timeout=config.latent_timeout,
                                        num_threads=config.num_threads, trace=config.trace)


class PolicyNode(Node):
    def __init__(self, runner=None, **node_kwargs):
        super().__init__("policy", **node_kwargs)
        self.config = c = common.declare_config(self, PolicyNodeConfig)
        self.runner = runner or load_runner(c)
        self.drops = common.DropCounter(self.get_logger())
        self.panda = c.robot == "panda"
        if self.panda:
            from lcb_ros.nodes import panda_observation
            self.obs = panda_observation.make_assembler(with_step=bool(c.sync_every))
        else:
            self.obs = common.ObservationAssembler(("rgb", "effector_xy", "effector_target_xy", "step")
                                                   if c.sync_every else common.ObservationAssembler.PARTS)
        self.latent = None            # newest valid lcb_msgs_py.latent.Latent
        self.instruction_id = None    # id of the newest instruction
        self.episode = None
        self.last_acted_ns = None     # stamp of the observation of the last action
        self.tick_due = False         # async: a timer tick found nothing new to answer
        self.holds = dict.fromkeys(HOLD_REASONS, 0)
        self.last_reason = "starting"
        self.counts = {"actions": 0, "sync_waits": 0, "deadline_missed": 0, "errors": 0, "goal_reached": 0}
        self.goal_was_reached = False  # the runner's goal_reached at the last action (its rising edge is sent)
        self.rate = common.RateMeter()
        self.latency = common.LatencyMeter()
        self.latent_age_s = float("nan")

        action_topic = topics.ARM_ACTION if self.panda else topics.ACTION
        self.pub_action = self.create_publisher(action_topic.msg_class(), action_topic.name,
                                                topics.qos_for(action_topic))
        self.pub_goal_reached = self.create_publisher(topics.GOAL_REACHED.msg_class(), topics.GOAL_REACHED.name,
                                                      topics.qos_for(topics.GOAL_REACHED))
        # Created before the observation's: rclpy runs the callbacks of one wait in creation order,
        # so a new episode's instruction and status that arrive with its first frame are read
        # before that frame is answered (not under the last episode's latent and history).
        events = SubscriptionEventCallbacks(deadline=self.on_deadline_missed)
        self.create_subscription(topics.LATENT.msg_class(), topics.LATENT.name, self.on_latent,
                                 topics.qos_for(topics.LATENT, c.latent_deadline), event_callbacks=events)
        self.create_subscription(topics.INSTRUCTION.msg_class(), topics.INSTRUCTION.name,
                                 self.on_instruction, topics.qos_for(topics.INSTRUCTION))
        self.create_subscription(topics.TASK_STATUS.msg_class(), topics.TASK_STATUS.name,
                                 self.on_status, topics.qos_for(topics.TASK_STATUS))
        on_obs = self.try_act if c.sync_every else self.on_observation
        if self.panda:
            panda_observation.subscribe(self, self.obs, self.drops, on_complete=on_obs)
        else:
            common.subscribe_observation(self, self.obs, self.drops, on_complete=on_obs,
                                         expected_hw=(c.image_height, c.image_width))
        self.timer = None if c.sync_every else self.create_timer(1.0 / c.rate_hz, self.try_act)
        self.diagnostics = common.DiagnosticsReporter(self, self.report, c.diagnostics_period)

    # -- inputs --------------------------------------------------------------------------------
    def on_latent(self, msg) -> None:
        try:
            self.latent = latent.latent_from_msg(msg, expected_dim=self.runner.latent_dim)
        except ValueError as exc:
            self.drops.drop(topics.LATENT.name, exc)
            return
        if self.config.sync_every:
            self.try_act()

    def on_instruction(self, msg) -> None:
        if not msg.data.strip():
            self.drops.drop(topics.INSTRUCTION.name, codecs.MalformedMessage("empty_instruction", "''"))
            return
        self.instruction_id = latent.instruction_id(msg.data)

    def on_status(self, msg) -> None:
        try:
            st, stamp = status.status_from_msg(msg)
        except ValueError as exc:
            self.drops.drop(topics.TASK_STATUS.name, exc)
            return
        if st.episode != self.episode:  # new episode: forget the effector history
            self.episode = st.episode
            self.runner.reset()
            self.goal_was_reached = False
        if self.config.sync_every and self.obs.add(stamp, "step", st.step):
            self.try_act()

    def on_deadline_missed(self, info) -> None:
        self.counts["deadline_missed"] = info.total_count

    def on_observation(self) -> None:
        if self.tick_due:
            self.try_act()

    # -- acting --------------------------------------------------------------------------------
    def try_act(self) -> None:
        if self.obs.latest is None or self.obs.latest[0] == self.last_acted_ns:
            self.tick_due = not self.config.sync_every
            return  # one action per observation; nothing new to answer
        self.tick_due = False
        stamp, obs = self.obs.latest
        if self.panda:
            from lcb_ros.nodes.panda_observation import observation
            obs = observation(obs)
        wait, z, age, forced_hold = self.choose_latent(stamp, obs)
        if wait:
            self.last_reason = "sync_wait"
            return
        t0 = common.steady_ns()
        try:
            result = self.runner.act(obs, z, age)
        except ValueError as exc:  # an observation the model cannot use: drop it, never crash
            self.counts["errors"] += 1
            self.drops.drop("observation", exc)
            return
        self.latency.add((common.steady_ns() - t0) * 1e-6)
        self.last_reason = forced_hold or (result.reason if result.held else "ok")
        if result.held:
            self.holds[self.last_reason] = self.holds.get(self.last_reason, 0) + 1
        if self.panda:
            from lcb_msgs_py.panda import arm_action_to_msg
            self.pub_action.publish(arm_action_to_msg(result.action, stamp))
        else:
            self.pub_action.publish(codecs.action_to_msg(result.action, stamp))
        if result.goal_reached and not self.goal_was_reached and self.latent is not None:
            self.pub_goal_reached.publish(latent.goal_reached_to_msg(stamp, self.latent.seq))
            self.counts["goal_reached"] += 1
        self.goal_was_reached = result.goal_reached
        self.last_acted_ns = stamp
        self.counts["actions"] += 1
        self.rate.tick(common.now_ns(self))

    def choose_latent(self, stamp: int, obs: dict):
        """-> (wait, z or None, age_s or None, forced hold reason or None)."""
        lat = self.latent
        if self.config.sync_every and obs["step"] % self.config.sync_every == 0:
            if lat is None or lat.stamp_ns < stamp:
                self.counts["sync_waits"] += 1
                return True, None, None, None
        if lat is None:
            self.latent_age_s = float("nan")
            return False, None, None, None
        # The bridge publishes a frame before the /clock of that instant, so a frame can be answered
        # while the node's clock still reads the step before; the frame's stamp is a time that has
        # certainly passed. Measuring at the clock alone would let a dead planner's latent act one
        # step past latent_timeout.
        now = max(common.now_ns(self), stamp)
        self.latent_age_s = max(0.0, (now - lat.stamp_ns) * 1e-9)
        if self.instruction_id is not None and lat.instruction_id != self.instruction_id:
            return False, None, None, "other_instruction"
        return False, lat.z, self.latent_age_s, None

    # -- diagnostics ---------------------------------------------------------------------------
    def report(self):
        values = {"rate_hz": self.rate.hz(), "latent_age_s": self.latent_age_s,
                  "latent_seq": self.latent.seq if self.latent else -1, **self.latency.as_values("act"),
                  **self.counts, **{f"holds[{k}]": v for k, v in self.holds.items()},
                  **self.drops.as_values(), "mode": f"sync every {self.config.sync_every}"
                  if self.config.sync_every else "async"}
        if self.last_reason == "ok":
            return "ok", "acting on the planner's latent", values
        if self.last_reason == "sync_wait":
            return "ok", "sync: waiting for a fresh latent", values
        return "warn", f"holding: {self.last_reason}", values


def main(args=None) -> int:
    return common.run_node(PolicyNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
