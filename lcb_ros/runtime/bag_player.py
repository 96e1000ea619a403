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

Waiting for the node under test (`wait_for`, `lcb bag play --wait-for action`): a topic the bags
hold but the player does not publish, because the live node answers it. Where a bag logged one of
its messages, the schedule pauses until the graph publishes one with the same header stamp (or
`wait_timeout_s` passes), then goes on. Log times come in whole sim steps and cannot say whether a
message reached the recorder before or after the node's answer to the frame of that step; waiting
puts everything the bag logged after the answer after it again, as it was live
(benchmarks/bag_replay.py measures what that changes). An answer counts for the bag being played
only: bags of different runs can carry the same sim stamps.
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
    # index of its bag in PlaybackPlan.bags
    bag: int = 0


@dataclass
class PlaybackPlan:
    """The bags to play, which of their topics, and how fast."""

    # bag directories, played in this order
    bags: list[Path]
    # topic name -> message type, of the topics that are played
    topics: dict[str, str]
    # playback speed: 2.0 plays twice as fast as recorded
    rate: float = 1.0
    # a topic of `topics` that is not published: the live node's answer is waited for instead
    # (module docstring); its message type must carry a header stamp
    wait_for: str | None = None

    def __post_init__(self):
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a positive finite number, got {self.rate!r}")
        if not self.bags:
            raise ValueError("no bags to play")
        if self.wait_for is not None and self.wait_for not in self.topics:
            raise ValueError(f"wait_for {self.wait_for!r} is not among the played topics {sorted(self.topics)}")

    @property
    def published(self) -> dict[str, str]:
        """topic -> message type of the topics the player publishes (all but wait_for)."""
        return {n: t for n, t in self.topics.items() if n != self.wait_for}

    def items(self) -> Iterator[PlayItem]:
        """The messages in playback order, bag after bag (read lazily: a bag's frames are not
        all held in memory)."""
        from lcb_ros.bags import read_bag_info

        end_ns = 0            # playback time of the latest message so far
        last_log_ns = None    # log time of the bag before's last message
        for index, path in enumerate(self.bags):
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
                    yield PlayItem(offset, conn.topic, conn.msgtype, bytes(raw), index)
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
                  exclude: list[str] | None = None, wait_for: str | None = None) -> PlaybackPlan:
    """A PlaybackPlan for a bag directory or a directory of bags (episode order). `topics` keeps
    only those, `exclude` drops those; a name that no bag holds is an error naming it. `wait_for`
    (a topic the bags hold, neither excluded nor left out by `topics`' choice) is not played but
    waited for."""
    from lcb_ros import bags as bag_io

    paths = bag_io.find_bags(path)
    if not paths:
        raise ValueError(f"no bags (metadata.yaml) under {str(path)!r}")
    held = held_topics(paths)
    waited = [wait_for] if wait_for else None
    for option, names in (("--topics", topics), ("--exclude", exclude), ("--wait-for", waited)):
        unknown = sorted(set(names or ()) - set(held))
        if unknown:
            raise ValueError(f"{option}: no bag under {str(path)!r} holds {unknown}; "
                             f"they hold {sorted(held)}")
    if wait_for and wait_for in (exclude or ()):
        raise ValueError(f"--wait-for {wait_for!r} is also in --exclude: a waited-for topic is never played anyway")
    chosen = {n: t for n, t in held.items()
              if ((not topics or n in topics) and n not in (exclude or ())) or n == wait_for}
    if not set(chosen) - {wait_for}:
        raise ValueError(f"no topic left to play under {str(path)!r}")
    return PlaybackPlan(bags=paths, topics=chosen, rate=rate, wait_for=wait_for)


def qos_for_topic(name: str):
    """The contract's QoS for a runtime topic, STATE for any other."""
    from lcb_msgs_py import qos

    topic = contract.lookup(name)
    return contract.qos_for(topic) if topic is not None else qos.STATE


def make_player(plan: PlaybackPlan, node_name: str = "bag_player", wait_timeout_s: float = 0.5, **node_kwargs):
    """A node with one publisher per played topic (and, with plan.wait_for, a subscription that
    hears the live answers); `play()` runs the schedule."""
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node

    from lcb_msgs_py.codecs import stamp_to_ns
    from lcb_ros.runtime.topic_tools import message_class

    if not (math.isfinite(wait_timeout_s) and wait_timeout_s > 0):
        raise ValueError(f"wait timeout must be a positive finite number of seconds, got {wait_timeout_s!r}")
    answer_class = message_class(plan.topics[plan.wait_for]) if plan.wait_for else None
    if answer_class is not None and not hasattr(answer_class(), "header"):
        raise ValueError(f"--wait-for {plan.wait_for!r}: its type {plan.topics[plan.wait_for]} has no header "
                         f"stamp, so an answer cannot be matched to the recorded message")

    class BagPlayer(Node):
        def __init__(self):
            super().__init__(node_name, **node_kwargs)
            self.plan = plan
            self.publishers_by_topic = {name: self.create_publisher(message_class(t), name, qos_for_topic(name))
                                        for name, t in plan.published.items()}
            self.counts = dict.fromkeys(plan.published, 0)
            # wait_for: the stamps heard live, and how the waits ended
            self.answered: set[int] = set()
            self.waits = {"answered": 0, "timed_out": 0}
            if answer_class is not None:
                self.create_subscription(answer_class, plan.wait_for,
                                         lambda m: self.answered.add(stamp_to_ns(m.header.stamp)),
                                         qos_for_topic(plan.wait_for))
            # the schedule's clock: steady, never the /clock this node may itself be publishing
            self.steady = Clock(clock_type=ClockType.STEADY_TIME)

        def play(self, spin_once, delay_s: float = 0.0) -> int:
            """Publish every item at its time; spin_once(timeout_sec) lets DDS and the executor
            run while waiting. A wait_for item pauses the schedule until its answer is heard.
            Returns the number of messages published."""
            t0 = self.steady.now().nanoseconds + int(delay_s * 1e9)
            bag = None
            for item in self.plan.items():
                if item.bag != bag:
                    # bags of different runs can share sim stamps: an answer counts for its own bag
                    bag = item.bag
                    self.answered.clear()
                while (wait := t0 + item.offset_ns - self.steady.now().nanoseconds) > 0:
                    spin_once(timeout_sec=min(wait * 1e-9, 0.05))
                if item.topic == self.plan.wait_for:
                    t0 += self._await_answer(item.cdr, spin_once)
                    continue
                self.publishers_by_topic[item.topic].publish(item.cdr)
                self.counts[item.topic] += 1
            return sum(self.counts.values())

        def _await_answer(self, cdr: bytes, spin_once) -> int:
            """Spin until the recorded message's stamp is heard live or the timeout passes; the
            ns it took."""
            from rclpy.serialization import deserialize_message

            stamp = stamp_to_ns(deserialize_message(cdr, answer_class).header.stamp)
            started = self.steady.now().nanoseconds
            deadline = started + int(wait_timeout_s * 1e9)
            while stamp not in self.answered and self.steady.now().nanoseconds < deadline:
                spin_once(timeout_sec=0.002)
            outcome = "answered" if stamp in self.answered else "timed_out"
            self.waits[outcome] += 1
            if outcome == "timed_out" and self.waits["timed_out"] == 1:
                self.get_logger().warning(
                    f"no live {self.plan.wait_for} of stamp {stamp / 1e9:.3f} s within {wait_timeout_s:g} s: is the "
                    f"node under test running, on this ROS_DOMAIN_ID, with use_sim_time? (said once; counted on)")
            return self.steady.now().nanoseconds - started

    return BagPlayer()


def play(path: str | Path, rate: float = 1.0, topics: list[str] | None = None, exclude: list[str] | None = None,
         delay_s: float = 1.0, linger_s: float = 0.5, wait_for: str | None = None, wait_timeout_s: float = 0.5) -> int:
    """`lcb bag play`: plan, wait `delay_s` for subscribers to be discovered, play, then keep the
    node up `linger_s` so reliable messages still in flight are delivered. Ctrl-C stops cleanly."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    for name, value in (("delay", delay_s), ("linger", linger_s)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number of seconds >= 0, got {value!r}")
    plan = plan_playback(path, rate, topics, exclude, wait_for)
    rclpy.init()
    player = None
    try:
        player = make_player(plan, wait_timeout_s=wait_timeout_s)
        executor = SingleThreadedExecutor()
        executor.add_node(player)
        waiting = f", waiting for the live {plan.wait_for}" if plan.wait_for else ""
        print(f"lcb bag play: {len(plan.bags)} bag(s), {len(plan.published)} topics, rate {plan.rate:g}{waiting}")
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
        if plan.wait_for:
            print(f"lcb bag play: {player.waits['answered']} recorded {plan.wait_for} messages answered live, "
                  f"{player.waits['timed_out']} not within {wait_timeout_s:g} s")
        return 0
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
