"""`lcb topic list | echo | hz`: the parts of ros2cli people need to debug, for hosts without it.

Subscriptions adapt their QoS to the publishers they find (as `ros2 topic echo` does): reliable
only if every publisher is reliable, transient-local only if every publisher is, so a best-effort
camera and a latched latent can both be echoed. Types are resolved from the graph
(`pkg/msg/Type` -> the generated Python class).
"""
from __future__ import annotations

import importlib
import math
import time
from collections import deque

import numpy as np


def message_class(type_name: str):
    """'pkg/msg/Type' -> the rclpy message class; ValueError naming the type if unavailable."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise ValueError(f"expected a message type 'pkg/msg/Type', got {type_name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name!r} is not installed in this Python") from None


def to_plain(msg, full: bool = False, max_items: int = 16):
    """A message as nested dicts/lists/scalars; long arrays shortened unless `full`."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: to_plain(getattr(msg, name), full, max_items) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)) or (hasattr(msg, "typecode") or isinstance(msg, np.ndarray)):
        values = list(msg)
        return _shorten([v.item() if hasattr(v, "item") else v for v in values], full, max_items)
    if isinstance(msg, (list, tuple)):
        return _shorten([to_plain(v, full, max_items) for v in msg], full, max_items)
    return msg


def _shorten(values: list, full: bool, max_items: int):
    if full or len(values) <= max_items:
        return values
    return values[:max_items] + [f"... ({len(values)} items)"]


def to_yaml(value, indent: int = 0) -> str:
    """YAML-ish text like `ros2 topic echo` prints."""
    pad = "  " * indent
    if isinstance(value, dict):
        lines = []
        for k, v in value.items():
            if isinstance(v, (dict, list)) and v:
                lines.append(f"{pad}{k}:")
                lines.append(to_yaml(v, indent + 1))
            else:
                lines.append(f"{pad}{k}: {_scalar(v)}")
        return "\n".join(lines)
    if isinstance(value, list):
        if all(not isinstance(v, (dict, list)) for v in value):
            return "\n".join(f"{pad}- {_scalar(v)}" for v in value)
        lines = []
        for v in value:
            inner = to_yaml(v, indent + 1).lstrip()
            lines.append(f"{pad}- {inner}")
        return "\n".join(lines)
    return f"{pad}{_scalar(value)}"


def _scalar(v) -> str:
    if isinstance(v, str):
        # quote what YAML would read as something else: '', '14', 'true', 'nan', 'a: b', ...
        import yaml

        plain = v != "" and v.strip() == v and ":" not in v and "\n" not in v
        if plain:
            try:
                plain = isinstance(yaml.safe_load(v), str)
            except yaml.YAMLError:
                plain = False
        return v if plain else repr(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    if isinstance(v, list):
        return "[]"
    if isinstance(v, dict):
        return "{}"
    return str(v)


def adapted_qos(publisher_qos: list):
    """QoS a subscriber should request to match all these offered profiles."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliable = bool(publisher_qos) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in publisher_qos)
    latched = bool(publisher_qos) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in publisher_qos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class ToolGraph:
    """A short-lived node for tools; SIGINT ends the tool cleanly."""

    def __init__(self, name: str, use_sim_time: bool = False):
        import rclpy
        from rclpy.parameter import Parameter

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node(name, parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and self.rclpy.ok():
            self.rclpy.spin_once(self.node, timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))

    def resolve(self, topic: str, wait_s: float = 5.0):
        """(full name, type name, adapted QoS) of a topic once a publisher shows up."""
        full = self.node.resolve_topic_name(topic)
        deadline = time.monotonic() + wait_s
        while True:
            types = dict(self.node.get_topic_names_and_types()).get(full)
            infos = self.node.get_publishers_info_by_topic(full)
            if types and infos:
                return full, types[0], adapted_qos([i.qos_profile for i in infos])
            if time.monotonic() >= deadline:
                raise ValueError(f"no publisher on topic {full!r} after {wait_s:.0f} s "
                                 f"(is ROS_DOMAIN_ID the same as the nodes'?)")
            self.spin_for(0.1)

    def close(self) -> None:
        self.node.destroy_node()
        if self.rclpy.ok():
            self.rclpy.shutdown()


def run_tool(fn) -> int:
    from rclpy.executors import ExternalShutdownException

    try:
        return fn()
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ValueError as exc:
        print(f"lcb topic: {exc}")
        return 2


def topic_list(wait_s: float = 3.0) -> int:
    def body():
        g = ToolGraph("lcb_topic_list")
        try:
            g.spin_for(wait_s)
            for name, types in sorted(g.node.get_topic_names_and_types()):
                print(f"{name} [{', '.join(types)}]")
        finally:
            g.close()
        return 0
    return run_tool(body)


def topic_echo(topic: str, count: int = 0, timeout_s: float = 0.0, full: bool = False) -> int:
    def body():
        g = ToolGraph("lcb_topic_echo")
        try:
            full_name, type_name, qos = g.resolve(topic)
            seen = [0]

            def on_msg(msg):
                seen[0] += 1
                print(to_yaml(to_plain(msg, full)), "---", sep="\n", flush=True)

            g.node.create_subscription(message_class(type_name), full_name, on_msg, qos)
            deadline = time.monotonic() + timeout_s if timeout_s > 0 else math.inf
            while g.rclpy.ok() and (count <= 0 or seen[0] < count) and time.monotonic() < deadline:
                g.rclpy.spin_once(g.node, timeout_sec=0.1)
        finally:
            g.close()
        return 0
    return run_tool(body)


def rate_stats(stamps_ns: list[int]) -> dict | None:
    """Rate and inter-arrival spread of a window of receive times (ns), or None if < 2."""
    if len(stamps_ns) < 2:
        return None
    gaps = np.diff(np.asarray(stamps_ns, dtype=np.float64)) * 1e-9  # (N-1,) seconds
    mean = float(gaps.mean())
    return {"rate_hz": 1.0 / mean if mean > 0 else math.inf, "min_s": float(gaps.min()),
            "max_s": float(gaps.max()), "std_s": float(gaps.std()), "window": len(stamps_ns)}


def topic_hz(topic: str, window: int = 100, duration_s: float = 0.0, use_sim_time: bool = False) -> int:
    if window < 2:
        print(f"lcb topic hz: --window must be >= 2 messages, got {window!r}")
        return 2

    def body():
        g = ToolGraph("lcb_topic_hz", use_sim_time=use_sim_time)
        try:
            full_name, type_name, qos = g.resolve(topic)
            arrivals: deque[int] = deque(maxlen=window)
            # raw: rates of image topics must not be limited by deserialisation
            g.node.create_subscription(message_class(type_name), full_name,
                                       lambda _data: arrivals.append(g.node.get_clock().now().nanoseconds),
                                       qos, raw=True)
            start, next_print = time.monotonic(), time.monotonic() + 1.0
            while g.rclpy.ok() and (duration_s <= 0 or time.monotonic() - start < duration_s):
                g.rclpy.spin_once(g.node, timeout_sec=0.05)
                if time.monotonic() >= next_print:
                    next_print += 1.0
                    s = rate_stats(list(arrivals))
                    print("no new messages" if s is None else
                          f"average rate: {s['rate_hz']:.3f}\n  min: {s['min_s']:.3f}s max: {s['max_s']:.3f}s "
                          f"std dev: {s['std_s']:.5f}s window: {s['window']}", flush=True)
        finally:
            g.close()
        return 0
    return run_tool(body)
