"""`lcb bag play`: publish recorded episode bags back onto the ROS graph, paced as recorded.

For pip-only users (`ros2 bag play` needs rosbag2, which PyPI does not have): replay an episode's
camera, poses, status and /clock into a live policy or planner node, or watch it with `lcb topic
echo`. Messages go out as the bag's CDR bytes (`Publisher.publish(bytes)`), so nothing is
deserialised and a replayed frame is byte for byte the recorded one.

Pacing: message i goes out (t_i - t_0) / rate after the first, t being the bag's log time (the
recorder's clock at receipt: sim time in a sim run). The bag's own /clock is replayed with
everything else, so subscribers with use_sim_time follow the recorded sim time, `rate` times as
fast. The schedule runs on the steady clock: a player must not take its pace from the /clock it
publishes. Several bags play one after another, each from its own first message. A bag's
carried-over messages (the newest latched values when its episode began, `lcb bag info` marks
them) go out first, at the bag's start; for latched topics that only repeats the state the
episode began in.

QoS: the topic contract's profile for the runtime's topics (lcb_msgs_py.topics), so a policy or
planner node matches the player as it matches the sim bridge; other topics get STATE.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from rosbags.rosbag2 import Reader

from lcb_msgs_py import topics as contract


@dataclass(frozen=True)
class PlayItem:
    """One message of the playback: when it goes out (ns after playback starts) and what it is."""

    offset_ns: int
    topic: str
    msgtype: str
    cdr: bytes


@dataclass
class PlaybackPlan:
    """The bags to play, which of their topics, and how fast."""

    # bag directories, played in this order
    bags: list[Path]
    # topic name -> message type, of the topics that are played
    topics: dict[str, str]
    # playback speed: 2.0 plays twice as fast as recorded
    rate: float = 1.0

    def __post_init__(self):
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a positive finite number, got {self.rate!r}")
        if not self.bags:
            raise ValueError("no bags to play")

    def items(self) -> Iterator[PlayItem]:
        """The messages in playback order, bag after bag (read lazily: a bag's frames are not
        all held in memory)."""
        from lcb_ros.bags import read_bag_info

        end_ns = 0            # playback time of the latest message so far
        last_log_ns = None    # log time of the bag before's last message
        for path in self.bags:
            # A carried-over message (its topic's first in the bag) is older than the episode, by
            # as long as the value stood before it began: it goes out when the bag starts, not
            # after that gap. The bag's own messages then keep their recorded spacing, and their
            # distance from the bag before if the clock ran on between them (one recording).
            carried = set(read_bag_info(path).carried_over)
            base = None       # (log time, playback time) of the bag's first own message
            with Reader(path) as reader:
                conns = [c for c in reader.connections if c.topic in self.topics]
                for conn, t_ns, raw in reader.messages(connections=conns):
                    was_carried = conn.topic in carried
                    carried.discard(conn.topic)
                    if was_carried and base is None:
                        offset = end_ns
                    else:
                        if base is None:
                            gap = t_ns - last_log_ns if last_log_ns is not None and t_ns >= last_log_ns else 0
                            base = (t_ns, end_ns + self._scaled(gap))
                        offset = base[1] + self._scaled(max(0, t_ns - base[0]))
                    end_ns = max(end_ns, offset)
                    bag_last_log_ns = t_ns  # messages come in log-time order
                    yield PlayItem(offset, conn.topic, conn.msgtype, bytes(raw))
            if base is not None:
                last_log_ns = bag_last_log_ns

    def _scaled(self, log_ns: int) -> int:
        return int(round(log_ns / self.rate))


def held_topics(paths: list[Path]) -> dict[str, str]:
    """topic -> message type, over every one of these bags."""
    from lcb_ros import bags as bag_io

    held: dict[str, str] = {}
    for p in paths:
        for name, t in bag_io.read_bag_info(p).topics.items():
            held.setdefault(name, t["type"])
    return held


def plan_playback(path: str | Path, rate: float = 1.0, topics: list[str] | None = None,
                  exclude: list[str] | None = None) -> PlaybackPlan:
    """A PlaybackPlan for a bag directory or a directory of bags (episode order). `topics` keeps
    only those, `exclude` drops those; a name that no bag holds is an error naming it."""
    from lcb_ros import bags as bag_io

    paths = bag_io.find_bags(path)
    if not paths:
        raise ValueError(f"no bags (metadata.yaml) under {str(path)!r}")
    held = held_topics(paths)
    for option, names in (("--topics", topics), ("--exclude", exclude)):
        unknown = sorted(set(names or ()) - set(held))
        if unknown:
            raise ValueError(f"{option}: no bag under {str(path)!r} holds {unknown}; "
                             f"they hold {sorted(held)}")
    chosen = {n: t for n, t in held.items() if (not topics or n in topics) and n not in (exclude or ())}
    if not chosen:
        raise ValueError(f"no topic left to play under {str(path)!r}")
    return PlaybackPlan(bags=paths, topics=chosen, rate=rate)


def qos_for_topic(name: str):
    """The contract's QoS for a runtime topic, STATE for any other."""
    from lcb_msgs_py import qos

    topic = contract.lookup(name)
    return contract.qos_for(topic) if topic is not None else qos.STATE


def make_player(plan: PlaybackPlan, node_name: str = "bag_player", **node_kwargs):
    """A node with one publisher per played topic; `play()` runs the schedule."""
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node

    from lcb_ros.runtime.topic_tools import message_class

    class BagPlayer(Node):
        def __init__(self):
            super().__init__(node_name, **node_kwargs)
            self.plan = plan
            self.publishers_by_topic = {name: self.create_publisher(message_class(t), name, qos_for_topic(name))
                                        for name, t in plan.topics.items()}
            self.counts = dict.fromkeys(plan.topics, 0)
            # the schedule's clock: steady, never the /clock this node may itself be publishing
            self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        def play(self, spin_once, delay_s: float = 0.0) -> int:
            """Publish every item at its time; spin_once(timeout_sec) lets DDS and the executor
            run while waiting. Returns the number of messages published."""
            t0 = self.steady.now().nanoseconds + int(delay_s * 1e9)
            for item in self.plan.items():
                while (wait := t0 + item.offset_ns - self.steady.now().nanoseconds) > 0:
                    spin_once(timeout_sec=min(wait * 1e-9, 0.05))
                self.publishers_by_topic[item.topic].publish(item.cdr)
                self.counts[item.topic] += 1
            return sum(self.counts.values())

    return BagPlayer()


def play(path: str | Path, rate: float = 1.0, topics: list[str] | None = None, exclude: list[str] | None = None,
         delay_s: float = 1.0, linger_s: float = 0.5) -> int:
    """`lcb bag play`: plan, wait `delay_s` for subscribers to be discovered, play, then keep the
    node up `linger_s` so reliable messages still in flight are delivered. Ctrl-C stops cleanly."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    for name, value in (("delay", delay_s), ("linger", linger_s)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
    plan = plan_playback(path, rate, topics, exclude)
    rclpy.init()
    player = None
    try:
        player = make_player(plan)
        executor = SingleThreadedExecutor()
        executor.add_node(player)
        print(f"lcb bag play: {len(plan.bags)} bag(s), {len(plan.topics)} topics, rate {plan.rate:g}")
        started = player.steady.now().nanoseconds
        try:
            player.play(executor.spin_once, delay_s)
            end = player.steady.now().nanoseconds + int(linger_s * 1e9)
            while player.steady.now().nanoseconds < end:
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            print("lcb bag play: stopped")
        seconds = (player.steady.now().nanoseconds - started) * 1e-9
        width = max(len(n) for n in player.counts)
        for name, n in sorted(player.counts.items()):
            print(f"  {name:<{width}}  {n:>6}")
        print(f"lcb bag play: published {sum(player.counts.values())} messages in {seconds:.1f} s")
        return 0
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
