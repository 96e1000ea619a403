"""recorder_node: one rosbag2 MCAP bag per episode, of every runtime topic (lcb_msgs_py.topics.RECORDED).

Thin shell over `lcb_ros.bags.EpisodeRecorder`: raw (CDR bytes) subscriptions are written without
deserialising; only task/status is decoded, to find episode boundaries and the episode facts that
go into the bag metadata. Bag timestamps are the node clock at receipt (sim time under
`use_sim_time`), as `ros2 bag record --use-sim-time` does. SIGINT/SIGTERM close the open bag
(metadata.yaml is written at close).

    ros2 run lcb_ros recorder_node --ros-args -p out_dir:=/tmp/bags -p use_sim_time:=true
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields
from pathlib import Path

from lcb_ros.bags import EpisodeInfo, header_stamp_ns, msgdef
from lcb_ros.runtime.episode_recorder import EpisodeRecorder

# Types whose first field is a builtin_interfaces/Time (a std_msgs/Header, or /clock's `clock`):
# their stamp routes them to an episode without deserialising.
STAMPED_TYPES = {"sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "geometry_msgs/msg/PoseStamped",
                 "geometry_msgs/msg/Vector3Stamped", "diagnostic_msgs/msg/DiagnosticArray",
                 "rosgraph_msgs/msg/Clock"}


@dataclass
class RecorderConfig:
    """Parameters of recorder_node."""

    out_dir: str = field(default="bags", metadata={
        "doc": "directory that receives one bag directory per episode (created if missing)"})
    topics: list[str] = field(default_factory=list, metadata={
        "doc": "topics to record (relative names resolve in the node's namespace); empty = all of RECORDED"})
    diagnostics_period_s: float = field(default=1.0, metadata={
        "doc": "period of the /diagnostics report, wall seconds (steady clock)"})
    reorder_window_s: float = field(default=1.0, metadata={
        "doc": "wall seconds a message waits before it is routed to an episode (cross-topic reordering)"})
    queue_depth: int = field(default=500, metadata={
        "doc": "reader history depth per topic (keep-last); deep so bursts are never overwritten unread"})

    def __post_init__(self):
        from lcb_msgs_py.topics import BY_NAME, RECORDED

        if not self.out_dir:
            raise ValueError(f"out_dir must be a directory path, got {self.out_dir!r}")
        if not self.topics:
            self.topics = [t.name for t in RECORDED]
        unknown = [t for t in self.topics if t not in BY_NAME]
        if unknown:
            raise ValueError(f"cannot record {unknown!r}: not in the topic contract {sorted(BY_NAME)}")
        if not self.diagnostics_period_s > 0:
            raise ValueError(f"diagnostics_period_s must be > 0, got {self.diagnostics_period_s!r}")
        if isinstance(self.queue_depth, bool) or not isinstance(self.queue_depth, int) or self.queue_depth < 1:
            raise ValueError(f"queue_depth must be an int >= 1, got {self.queue_depth!r}")
        if not 0.0 <= self.reorder_window_s <= 60.0:
            raise ValueError(f"reorder_window_s must be in [0, 60] s, got {self.reorder_window_s!r}")


def rosbags_qos(profile):
    """rclpy QoSProfile -> the rosbags Qos recorded as the topic's offered profile."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(duration):
        ns = duration.nanoseconds
        return QosTime(ns // 10**9, ns % 10**9) if ns > 0 else QosTime(0, 0)

    return [Qos(QosHistory(int(profile.history)), int(profile.depth),
                QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
                t(profile.deadline), t(profile.lifespan), QosLiveliness(int(profile.liveliness)),
                t(profile.liveliness_lease_duration), bool(profile.avoid_ros_namespace_conventions))]


def make_node(node_name: str = "recorder"):
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rclpy.qos import HistoryPolicy, QoSProfile
    from rclpy.serialization import deserialize_message

    from lcb_msgs_py import qos as lq
    from lcb_msgs_py.codecs import MalformedMessage
    from lcb_msgs_py.status import diagnostic_array, diagnostic_status, status_from_msg
    from lcb_msgs_py.topics import BY_NAME, DIAGNOSTICS, TASK_START, TASK_STATUS

    class RecorderNode(Node):
        def __init__(self):
            super().__init__(node_name)
            docs = {f.name: ParameterDescriptor(description=f.metadata["doc"]) for f in fields(RecorderConfig)}
            # topics is a string array: [""] declares its type (an empty list would not)
            for name, default in (("out_dir", RecorderConfig.out_dir), ("topics", [""]),
                                  ("diagnostics_period_s", RecorderConfig.diagnostics_period_s),
                                  ("reorder_window_s", RecorderConfig.reorder_window_s),
                                  ("queue_depth", RecorderConfig.queue_depth)):
                self.declare_parameter(name, default, docs[name])
            topics = [t for t in self.get_parameter("topics").value if t]
            self.config = RecorderConfig(out_dir=self.get_parameter("out_dir").value, topics=topics,
                                         diagnostics_period_s=self.get_parameter("diagnostics_period_s").value,
                                         reorder_window_s=self.get_parameter("reorder_window_s").value,
                                         queue_depth=self.get_parameter("queue_depth").value)
            contract = [BY_NAME[n] for n in self.config.topics]
            for topic in contract:  # build definitions now, not when the first episode starts
                msgdef(topic.type_name)
            # carried into each new bag: latched topics, and the task/start request that began it
            latched = tuple(t.name for t in contract if t.qos in ("LATCHED", "LATENT") or t is TASK_START)
            self.recorder = EpisodeRecorder(Path(self.config.out_dir).expanduser(), latched_topics=latched,
                                            reorder_window_s=self.config.reorder_window_s)
            # the reorder window is about DDS delivery, so it runs on a steady clock, not sim time
            self._steady = Clock(clock_type=ClockType.STEADY_TIME)
            self._flush_timer = self.create_timer(0.2, self._flush, clock=self._steady)
            self.malformed: dict[str, int] = {}
            self._subs = []
            for topic in contract:
                # the latent is subscribed without a deadline: an infinite requested deadline
                # matches any offered one, and the recorder must never miss the planner
                profile = lq.latent_qos(0.0) if topic.qos == "LATENT" else lq.by_name(topic.qos)
                # what the publisher offers (the latent with its default deadline), for the bag's metadata
                qos_meta = rosbags_qos(lq.latent_qos() if topic.qos == "LATENT" else profile)
                # a deep reader history: a burst (image + poses + status + clock at each step)
                # must not overwrite samples before this single-threaded executor takes them;
                # depth does not affect QoS matching
                reader = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.config.queue_depth,
                                    reliability=profile.reliability, durability=profile.durability,
                                    deadline=profile.deadline)
                self._subs.append(self.create_subscription(
                    topic.msg_class(), topic.name,
                    lambda data, t=topic, q=qos_meta: self._on_raw(t, q, data), reader, raw=True))
            # whether this subscription has matched the simulator's: until then an episode's first
            # steps would reach nobody, so the demos wait for `status_publishers` >= 1 to start one
            self._status_sub = self._subs[contract.index(TASK_STATUS)] if TASK_STATUS in contract else None
            self._status_name = TASK_STATUS.name
            self._status_cls = TASK_STATUS.msg_class()
            self._diag_pub = self.create_publisher(DIAGNOSTICS.msg_class(), DIAGNOSTICS.name, lq.STATE)
            # steady clock like the other nodes' reports: a paused sim (lockstep) still hears from us
            self._diag_timer = self.create_timer(self.config.diagnostics_period_s, self._publish_diagnostics,
                                                 clock=self._steady)
            self._make_diag = (diagnostic_array, diagnostic_status)
            self._status_from_msg, self._malformed_cls = status_from_msg, MalformedMessage
            self._deserialize = deserialize_message
            self.get_logger().info(f"recording {len(contract)} topics into {self.recorder.out_dir}")

        def _wall_s(self) -> float:
            return self._steady.now().nanoseconds * 1e-9

        def _flush(self) -> None:
            before = self.recorder.stats.bags_closed
            self.recorder.flush(self._wall_s())
            for path in self.recorder.stats.closed_paths[before:]:
                self.get_logger().info(f"closed {path}")

        def _route_ns(self, topic, data: bytes) -> int | None:
            # Stamped messages route by their stamp (it is at most a step old when they arrive).
            # Everything else, including the latent, by receive time: a latent's planning stamp
            # can be seconds older than its arrival (planner latency, longer than the reorder
            # window), and it belongs with the episode in which the policy received it.
            return header_stamp_ns(data) if topic.type_name in STAMPED_TYPES else None

        def _on_raw(self, topic, qos_meta, data: bytes) -> None:
            t_ns = self.get_clock().now().nanoseconds
            if topic.name == self._status_name:
                self._on_status(data)
            self.recorder.on_message(topic.name, topic.type_name, t_ns, self._route_ns(topic, data), data,
                                     qos_meta, self._wall_s())

        def _on_status(self, data: bytes) -> None:
            try:
                status, stamp_ns = self._status_from_msg(self._deserialize(data, self._status_cls))
                info = EpisodeInfo(episode_id=status.episode, family=status.family,
                                   instruction=status.instruction, seed=status.seed,
                                   success=status.success, steps=status.step, done=status.done)
            except (self._malformed_cls, ValueError) as exc:
                kind = getattr(exc, "kind", "task_status")
                self.malformed[kind] = self.malformed.get(kind, 0) + 1
                if self.malformed[kind] == 1:
                    self.get_logger().warning(f"malformed task status ({kind}), counted and ignored: {exc}")
                return
            before = self.recorder.bag_path
            self.recorder.on_status(info, stamp_ns, self._wall_s())
            if self.recorder.bag_path != before:
                self.get_logger().info(f"episode {info.episode_id} ({info.family}): recording {self.recorder.bag_path}")

        def _publish_diagnostics(self) -> None:
            array, status = self._make_diag
            s = self.recorder.stats
            values = {"bags_closed": s.bags_closed, "messages_written": s.messages_written,
                      "dropped_outside_episode": s.dropped_outside_episode, "dropped_late": s.dropped_late,
                      "current_bag": str(self.recorder.bag_path or ""),
                      "status_publishers": self._status_sub.get_publisher_count() if self._status_sub else 0,
                      **{f"malformed_{k}": v for k, v in self.malformed.items()}}
            level = "warn" if self.malformed else "ok"
            self._diag_pub.publish(array(self.get_clock().now().nanoseconds,
                                         [status(f"lcb_ros/{self.get_name()}", values, level=level,
                                                 hardware_id="lcb_ros")]))

        def close(self) -> list[Path]:
            paths = self.recorder.close()
            s = self.recorder.stats
            for path in paths:  # print: the logger may be gone after shutdown
                print(f"[recorder] closed {path}", flush=True)
            print(f"[recorder] {s.bags_closed} bags, {s.messages_written} messages written; dropped: "
                  f"{s.dropped_outside_episode} before the first episode, {s.dropped_late} late", flush=True)
            return paths

    return RecorderNode()


def main(args: list[str] | None = None) -> int:
    # The shared Jazzy main: it closes the bags (node.close writes metadata.yaml) on every exit
    # path, and treats a signal that lands while the executor builds its wait set as a clean stop.
    from lcb_ros.nodes import common

    return common.run_node(make_node, args=args)


if __name__ == "__main__":
    sys.exit(main())
