"""Helpers shared by the rclpy node shells: parameters -> config, drop counting, rates,
/diagnostics, observation assembly, and the Jazzy-style main().

Nothing here knows about models or physics; it is the plumbing every node needs once.
"""
from __future__ import annotations

import dataclasses
import faulthandler
import math
import signal
import sys
from collections import Counter, deque

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rcl_interfaces.msg import ParameterDescriptor

from lcb_msgs_py import codecs, status, topics

_PARAM_TYPES = (bool, int, float, str)
# Clean-up after spin (close, destroy_node, shutdown) normally takes well under a second; if it takes
# longer than this, every thread's stack goes to stderr (the node's log) so a stuck stop says where.
SHUTDOWN_REPORT_S = 10.0


def declare_config(node, config_cls, prefix: str = ""):
    """Declare one read-only parameter per field of the dataclass `config_cls` (defaults from
    the dataclass; the field's `metadata["doc"]` becomes the description), read them (YAML
    files and `-p` overrides apply), and build the config, whose `__post_init__` validates.

    ints are accepted for float fields (YAML `rate_hz: 10`); anything else of the wrong type
    raises ValueError naming the parameter and the value.
    """
    values = {}
    for f in dataclasses.fields(config_cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if type(default) not in _PARAM_TYPES:
            raise TypeError(f"{config_cls.__name__}.{f.name}: unsupported parameter type {type(default)}")
        desc = ParameterDescriptor(description=f.metadata.get("doc", ""), read_only=True,
                                   dynamic_typing=True)
        value = node.declare_parameter(prefix + f.name, default, desc).value
        values[f.name] = _coerce(prefix + f.name, value, type(default))
    return config_cls(**values)


def _coerce(name: str, value, expected: type):
    if expected is float and type(value) is int:
        return float(value)
    if type(value) is not expected:
        raise ValueError(f"parameter {name!r} must be {expected.__name__}, got {value!r}")
    return value


def require(condition: bool, message: str) -> None:
    """Raise ValueError(message) unless condition; for config __post_init__ checks."""
    if not condition:
        raise ValueError(message)


def positive_finite(name: str, value: float) -> None:
    require(isinstance(value, (int, float)) and math.isfinite(value) and value > 0,
            f"{name} must be a positive finite number, got {value!r}")


class DropCounter:
    """Counts malformed messages per (topic, kind); logs the first of each kind only, so a
    flood of bad messages cannot flood the log. Never raises."""

    def __init__(self, logger):
        self.logger = logger
        self.counts: Counter = Counter()

    def drop(self, topic: str, exc: Exception) -> None:
        kind = getattr(exc, "kind", type(exc).__name__)
        key = f"{topic}:{kind}"
        self.counts[key] += 1
        if self.counts[key] == 1:
            self.logger.warning(f"dropping malformed message on {topic!r} ({exc}); "
                                f"further {kind!r} drops on this topic are only counted")

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_values(self) -> dict:
        return {"dropped_total": self.total, **{f"dropped[{k}]": v for k, v in sorted(self.counts.items())}}


class RateMeter:
    """Event rate over a sliding window of event times (ns of the node's clock)."""

    def __init__(self, window: int = 50):
        self.times: deque = deque(maxlen=window)
        self.count = 0

    def tick(self, now_ns: int) -> None:
        self.times.append(now_ns)
        self.count += 1

    def hz(self) -> float:
        if len(self.times) < 2 or self.times[-1] <= self.times[0]:
            return 0.0
        return (len(self.times) - 1) / ((self.times[-1] - self.times[0]) * 1e-9)


class LatencyMeter:
    """Mean / max of the last `window` durations in milliseconds."""

    def __init__(self, window: int = 50):
        self.ms: deque = deque(maxlen=window)

    def add(self, ms: float) -> None:
        self.ms.append(float(ms))

    def as_values(self, name: str) -> dict:
        if not self.ms:
            return {f"{name}_ms_mean": float("nan"), f"{name}_ms_max": float("nan")}
        return {f"{name}_ms_mean": sum(self.ms) / len(self.ms), f"{name}_ms_max": max(self.ms)}


class DiagnosticsReporter:
    """Publishes one DiagnosticStatus on /diagnostics every `period_s` of *wall* time.

    The timer runs on the steady clock so a node that waits (lockstep mode, paused sim time)
    still reports why; the message is stamped with the node's (ROS) clock.
    `report()` returns (level, message, values).
    """

    def __init__(self, node, report, period_s: float = 1.0):
        self.node, self.report = node, report
        self.name = f"lcb_ros/{node.get_name()}"
        self.pub = node.create_publisher(topics.DIAGNOSTICS.msg_class(), topics.DIAGNOSTICS.name,
                                         topics.qos_for(topics.DIAGNOSTICS))
        self.timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        level, message, values = self.report()
        entry = status.diagnostic_status(self.name, values, level=level, message=message,
                                         hardware_id=self.node.get_fully_qualified_name())
        self.pub.publish(status.diagnostic_array(now_ns(self.node), [entry]))


def now_ns(node) -> int:
    """The node's clock (sim time under use_sim_time) in ns; never the wall clock."""
    return node.get_clock().now().nanoseconds


class ObservationAssembler:
    """Pairs the image, effector pose and effector target of the same stamp into one observation.

    The sim bridge stamps all three with the step's sim time; they arrive on separate topics in
    any order. `latest` is the newest stamp for which all three have arrived.
    """

    PARTS = ("rgb", "effector_xy", "effector_target_xy")

    def __init__(self, parts=PARTS, keep: int = 4):
        self.parts = tuple(parts)
        self.keep = keep
        self.pending: dict[int, dict] = {}
        self.latest: tuple[int, dict] | None = None

    def add(self, stamp_ns: int, part: str, value) -> bool:
        """Store one part; True if this completed a newer observation."""
        if self.latest is not None and stamp_ns <= self.latest[0]:
            return False
        parts = self.pending.setdefault(stamp_ns, {})
        parts[part] = value
        if len(parts) < len(self.parts):
            for old in sorted(self.pending)[:-self.keep]:
                del self.pending[old]
            return False
        self.latest = (stamp_ns, parts)
        for old in [s for s in self.pending if s <= stamp_ns]:
            del self.pending[old]
        return True

    def clear(self) -> None:
        self.pending.clear()
        self.latest = None


def subscribe_parts(node, assembler: ObservationAssembler, drops: DropCounter, parts, on_complete=None,
                    callback_group=None) -> list:
    """One subscription per (topic, part, decode) of `parts`, feeding `assembler` with the decoded
    value under the message's stamp; a message `decode` rejects (ValueError) is counted and dropped.
    `on_complete()` runs when a stamp has every part."""

    def handler(topic, part, decode):
        def cb(msg):
            try:
                value = decode(msg)
            except ValueError as exc:
                drops.drop(topic.name, exc)
                return
            if assembler.add(codecs.stamp_to_ns(msg.header.stamp), part, value) and on_complete:
                on_complete()
        return node.create_subscription(topic.msg_class(), topic.name, cb, topics.qos_for(topic),
                                        callback_group=callback_group)

    return [handler(topic, part, decode) for topic, part, decode in parts]


def subscribe_observation(node, assembler: ObservationAssembler, drops: DropCounter, on_complete=None,
                          expected_hw=None, callback_group=None):
    """Subscribe to image, ee_pose and ee_target, feeding `assembler`; malformed -> dropped."""
    parts = [(topics.IMAGE, "rgb", lambda m: codecs.image_from_msg(m, expected_hw)),
             (topics.EE_POSE, "effector_xy", codecs.pose_from_msg),
             (topics.EE_TARGET, "effector_target_xy", codecs.pose_from_msg)]
    return subscribe_parts(node, assembler, drops, parts, on_complete, callback_group)


def run_node(make_node, args=None, executor=None) -> int:
    """Jazzy-style main: init, build, spin until Ctrl-C / SIGTERM / shutdown, then clean up.

    rclpy's default signal handling covers SIGINT and SIGTERM (both shut the context down, which
    ends spin with ExternalShutdownException). A bad parameter exits with code 2 and says which.
    SIGUSR1 prints every thread's stack to stderr; so does a clean-up that takes over SHUTDOWN_REPORT_S.
    """
    rclpy.init(args=args)
    if hasattr(signal, "SIGUSR1"):  # `kill -USR1 <pid>`: every thread's stack to stderr, the node goes on
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    node = None
    try:
        try:
            node = make_node()
        except ValueError as exc:  # invalid parameters: the config names the bad value
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except Exception:
            if rclpy.ok():
                raise
            return 0  # SIGINT/SIGTERM arrived while starting up: a clean stop, not a crash
        executor = executor or SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # a signal can shut the context down while the executor builds its wait set; rclpy then
        # raises RCLError instead of ExternalShutdownException. That is still a clean stop.
        if rclpy.ok():
            raise
    finally:
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S, exit=False)
        try:
            if node is not None:
                close = getattr(node, "close", None)
                if close:
                    close()
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return 0


def steady_ns() -> int:
    """Monotonic wall time in ns, for measuring compute latency (not for stamping)."""
    return Clock(clock_type=ClockType.STEADY_TIME).now().nanoseconds
