"""`lcb run NODE --help`: a node's parameters (from its config dataclass) and its topics (from
the contract), printed without starting ROS.

rclpy nodes ignore `--help` and run; a pip-only user has no `ros2 param describe` either. Each
node's parameters are the fields of one dataclass whose `metadata["doc"]` is also the parameter's
ROS description, so this listing and the running node cannot disagree.
"""
from __future__ import annotations

import dataclasses
import importlib

# executable -> (module, config dataclass, the name the topic contract gives the node)
NODE_CONFIGS = {
    "planner_node": ("lcb_ros.nodes.planner_node", "PlannerNodeConfig", "planner_node"),
    "policy_node": ("lcb_ros.nodes.policy_node", "PolicyNodeConfig", "policy_node"),
    "sim_bridge_node": ("sim_bridge.node", "SimBridgeConfig", "sim_bridge_node"),
    "recorder_node": ("lcb_ros.nodes.recorder_node", "RecorderConfig", "recorder"),
}


def parameters(config_cls) -> list[tuple[str, str, str, str]]:
    """(name, type, default, doc) of every field of a node's config dataclass."""
    rows = []
    for f in dataclasses.fields(config_cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        rows.append((f.name, type(default).__name__, repr(default), f.metadata.get("doc", "")))
    return rows


def node_topics(contract_name: str) -> tuple[list[str], list[str]]:
    """(published, subscribed) 'name (type)' of a node, as the topic contract lists them; the
    7-DoF arm's topics (topics.PANDA) are marked."""
    from lcb_msgs_py import topics

    def listed(topic, field: str) -> str | None:
        names = [e.strip().partition(" ")[0] for e in field.split(",")]
        if contract_name not in names and field != "every node":
            return None
        return f"{topic.name} ({topic.type_name})" + ("  [robot:=panda]" if topic in topics.PANDA else "")

    entries = topics.ALL + topics.PANDA
    published = [line for t in entries if (line := listed(t, t.publisher))]
    if contract_name == "recorder":  # it records whatever its `topics` parameter names
        return published, [f"{t.name} ({t.type_name})" for t in topics.RECORDED] + \
            ["(robot:=panda runs: lcb_msgs_py.topics.PANDA_RECORDED, passed as `topics`)"]
    return published, [line for t in entries if (line := listed(t, t.subscribers))]


def node_help(executable: str) -> str:
    module_name, class_name, contract_name = NODE_CONFIGS[executable]
    module = importlib.import_module(module_name)
    summary = (module.__doc__ or "").strip().split("\n\n")[0]
    rows = parameters(getattr(module, class_name))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = [summary, "", "parameters (--ros-args -p NAME:=VALUE, or --params-file FILE; "
                          "`lcb launch` reads config/lcb.yaml):"]
    for name, kind, default, doc in rows:
        lines.append(f"  {name:<{widths[0]}}  {kind:<{widths[1]}}  {default:<{widths[2]}}  {doc}")
    published, subscribed = node_topics(contract_name)
    lines += ["", "publishes:"] + [f"  {t}" for t in published]
    lines += ["subscribes:"] + [f"  {t}" for t in subscribed]
    return "\n".join(lines)
