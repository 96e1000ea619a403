"""planner_node: the slow loop. Instruction + newest image -> Planner.plan -> z_ACT and reply text.

The LLM runs in a worker thread; the executor thread only stores the newest image, status and
instruction and files a re-plan request, so subscriptions keep flowing during a plan of any length
and a request made while planning replaces the older one (the newest wins).
A re-plan is requested when the episode changes, when the instruction changes, and each time the
task-status step crosses a multiple of `replan_every` (40 environment steps in the paper), and,
with `replan_on_goal`, when the policy says the goal of the newest latent is reached. Each
request names the observation stamp it wants; the worker plans from the first image at least that
new, so in lockstep/sync mode the latent for step k is computed from the image of step k.
The latent is stamped with that image's time (see lcb_msgs_py.latent) and published
transient-local, with the reply text on planner/reply.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field

from rclpy.node import Node

from lcb_msgs_py import codecs, latent, qos, status, topics
from lcb_ros.chat_data import request_message
from lcb_ros.nodes import common


@dataclass
class PlannerNodeConfig:
    """Parameters of planner_node."""

    checkpoint: str = field(default="", metadata={"doc": "planner checkpoint dir; '' = the shipped default"})
    instruction: str = field(default="", metadata={
        "doc": "instruction to use until one arrives on the instruction topic ('' = wait for the topic)"})
    prompt_template: str = field(default="Can you {instruction}?", metadata={
        "doc": "user turn sent to the planner for a bare instruction phrase; {instruction} is replaced. "
               "A request ending in '.', '?' or '!' (a question, a worded request) is sent as written"})
    mode: str = field(default="short", metadata={"doc": "planner reply mode: short | full"})
    replan_every: int = field(default=40, metadata={"doc": "re-plan every N environment steps"})
    replan_on_goal: bool = field(default=False, metadata={
        "doc": "also re-plan on the frame after policy/goal_reached names the newest latent"})
    image_width: int = field(default=320, metadata={"doc": "expected camera width (others are dropped)"})
    image_height: int = field(default=180, metadata={"doc": "expected camera height"})
    latent_deadline: float = field(default=qos.DEFAULT_LATENT_DEADLINE_S, metadata={
        "doc": "wall-seconds deadline offered on the latent topic (0 = off)"})
    diagnostics_period: float = field(default=1.0, metadata={"doc": "wall seconds between /diagnostics"})

    def __post_init__(self):
        common.require(self.mode in ("short", "full"), f"mode must be 'short' or 'full', got {self.mode!r}")
        common.require(self.replan_every >= 1, f"replan_every must be >= 1, got {self.replan_every!r}")
        common.require("{instruction}" in self.prompt_template,
                       f"prompt_template must contain '{{instruction}}', got {self.prompt_template!r}")
        for name in ("image_width", "image_height"):
            common.require(getattr(self, name) > 0, f"{name} must be > 0, got {getattr(self, name)!r}")
        common.require(self.latent_deadline >= 0, f"latent_deadline must be >= 0, got {self.latent_deadline!r}")
        common.positive_finite("diagnostics_period", self.diagnostics_period)


def load_planner(config: PlannerNodeConfig):
    from lcb_ros.planner import Planner

    return Planner.from_pretrained(config.checkpoint or None)


class PlannerNode(Node):
    def __init__(self, planner=None, **node_kwargs):
        super().__init__("planner", **node_kwargs)
        self.config = c = common.declare_config(self, PlannerNodeConfig)
        self.planner = planner or load_planner(c)
        self.drops = common.DropCounter(self.get_logger())
        self.cv = threading.Condition()
        # shared with the worker; guarded by self.cv
        self.instruction = c.instruction.strip() or None
        self.image = None             # (stamp_ns, (H, W, 3) uint8)
        self.episode = -1
        self.family: str | None = None
        self.previous_reply: str | None = None  # this episode's last reply (long-horizon context)
        self.planned_step = None      # status step of the last request in this episode
        self.request_ns = 0 if self.instruction else None   # plan from an image at least this new
        self.stopping = False
        self.busy = False
        # worker-side state and counters
        self.seq = 0
        self.counts = {"plans": 0, "not_actionable": 0, "plan_errors": 0, "goal_replans": 0}
        self.latency = common.LatencyMeter(window=20)
        self.rate = common.RateMeter(window=10)
        self.last_reply = ""

        self.pub_latent = self.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name,
                                                topics.qos_for(topics.LATENT, c.latent_deadline))
        self.pub_reply = self.create_publisher(topics.REPLY.msg_class(), topics.REPLY.name,
                                               topics.qos_for(topics.REPLY))
        # The image last: rclpy runs one wait's callbacks in creation order, so a new episode's
        # instruction and status that arrive with its first frame are read before that frame
        # wakes the worker (policy_node does the same).
        self.create_subscription(topics.INSTRUCTION.msg_class(), topics.INSTRUCTION.name,
                                 self.on_instruction, topics.qos_for(topics.INSTRUCTION))
        self.create_subscription(topics.TASK_STATUS.msg_class(), topics.TASK_STATUS.name,
                                 self.on_status, topics.qos_for(topics.TASK_STATUS))
        self.create_subscription(topics.IMAGE.msg_class(), topics.IMAGE.name, self.on_image,
                                 topics.qos_for(topics.IMAGE))
        if c.replan_on_goal:
            self.create_subscription(topics.GOAL_REACHED.msg_class(), topics.GOAL_REACHED.name,
                                     self.on_goal_reached, topics.qos_for(topics.GOAL_REACHED))
        self.diagnostics = common.DiagnosticsReporter(self, self.report, c.diagnostics_period)
        self.worker = threading.Thread(target=self.work, name="planner_worker", daemon=True)
        self.worker.start()

    # -- inputs (executor thread) --------------------------------------------------------------
    def on_image(self, msg) -> None:
        try:
            rgb = codecs.image_from_msg(msg, (self.config.image_height, self.config.image_width))
        except ValueError as exc:
            self.drops.drop(topics.IMAGE.name, exc)
            return
        with self.cv:
            self.image = (codecs.stamp_to_ns(msg.header.stamp), rgb)
            # Wake the worker only when this frame satisfies a request: a wake-up per frame let a
            # flood of frames keep the worker from ever re-taking the lock (Python locks are not fair).
            if self._ready():
                self.cv.notify_all()

    def on_instruction(self, msg) -> None:
        text = msg.data.strip()
        if not text:
            self.drops.drop(topics.INSTRUCTION.name, codecs.MalformedMessage("empty_instruction", "''"))
            return
        with self.cv:
            if text != self.instruction:
                self.instruction = text
                # Plan from the first frame *after* the change: at an episode switch the bridge
                # publishes the new instruction before the new episode's first observation.
                self._request(self.image[0] + 1 if self.image else 0)

    def on_status(self, msg) -> None:
        try:
            st, stamp = status.status_from_msg(msg)
        except ValueError as exc:
            self.drops.drop(topics.TASK_STATUS.name, exc)
            return
        with self.cv:
            if st.episode != self.episode:
                self.episode, self.planned_step = st.episode, None
                self.family, self.previous_reply = st.family, None
            if st.done:
                return
            n = self.config.replan_every
            if self.planned_step is None or st.step // n > self.planned_step // n:
                self.planned_step = st.step
                self._request(stamp)

    def on_goal_reached(self, msg) -> None:
        try:
            stamp, seq = latent.goal_reached_from_msg(msg)
        except ValueError as exc:
            self.drops.drop(topics.GOAL_REACHED.name, exc)
            return
        with self.cv:
            # about an older plan (this node has planned since, or the worker is publishing one): ignore
            if seq != self.seq - 1 or self.busy:
                return
            self.counts["goal_replans"] += 1
            self._request(stamp + 1)   # from the frame after the one the policy saw it on

    def _request(self, stamp_ns: int) -> None:
        self.request_ns = stamp_ns
        self.cv.notify_all()

    # -- planning (worker thread) --------------------------------------------------------------
    def _ready(self) -> bool:
        return self.stopping or (self.request_ns is not None and self.instruction is not None
                                 and self.image is not None and self.image[0] >= self.request_ns)

    def work(self) -> None:
        while True:
            with self.cv:
                self.cv.wait_for(self._ready)
                if self.stopping:
                    return
                (stamp, rgb), instruction, episode = self.image, self.instruction, self.episode
                self.request_ns, self.busy = None, True
            try:
                self.plan_once(stamp, rgb, instruction, episode)
            finally:
                with self.cv:
                    self.busy = False

    def plan_once(self, stamp: int, rgb, instruction: str, episode: int) -> None:
        # The parameter spells the slot {instruction} for users; chat_data's templates spell it {i}.
        template = self.config.prompt_template.replace("{instruction}", "{i}")
        content = request_message(self.family, instruction, self.previous_reply, template,
                                  sort_previous_step=self.planner.config.sort_previous_step)
        conversation = [{"role": "user", "content": content}]
        t0 = common.steady_ns()
        try:
            result = self.planner.plan(rgb, conversation, mode=self.config.mode)
        except (ValueError, RuntimeError) as exc:  # a failed plan is reported, never fatal
            self.counts["plan_errors"] += 1
            self.drops.drop("plan", exc)
            return
        self.latency.add((common.steady_ns() - t0) * 1e-6)
        self.counts["plans"] += 1
        self.rate.tick(common.now_ns(self))
        self.last_reply = result.text
        if episode == self.episode:
            self.previous_reply = result.text
        self.pub_reply.publish(topics.REPLY.msg_class()(data=result.text))
        if result.z_act is None:
            self.counts["not_actionable"] += 1
            return
        self.pub_latent.publish(latent.latent_to_msg(result.z_act, stamp, latent.instruction_id(instruction),
                                                     episode=episode, seq=self.seq))
        self.seq += 1

    # -- diagnostics and shutdown --------------------------------------------------------------
    def report(self):
        with self.cv:
            instruction, busy = self.instruction, self.busy
        values = {"plan_rate_hz": self.rate.hz(), **self.latency.as_values("plan"), **self.counts,
                  "latent_seq": self.seq - 1, "busy": busy, "episode": self.episode,
                  **self.drops.as_values()}
        if instruction is None:
            return "warn", "waiting for an instruction", values
        return "ok", f"last reply: {self.last_reply!r}", values

    def close(self) -> None:
        with self.cv:
            self.stopping = True
            self.cv.notify_all()
        self.worker.join(timeout=10.0)


def main(args=None) -> int:
    return common.run_node(PlannerNode, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
