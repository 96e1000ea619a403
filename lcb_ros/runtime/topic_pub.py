"""`lcb topic pub`: publish a message given as YAML, like `ros2 topic pub`, for hosts without ros2cli.

What a pip-only user needs it for: start an episode on a running launch (`task/start
"{data: separate 3}"`), or give the planner a request or a question (`instruction "{data: 'What
is left of the red moon?'}"`, then `lcb topic echo planner/reply`). The runtime's topics take
their type and QoS from the contract (lcb_msgs_py.topics); any other topic needs `--type` and
gets the STATE profile.

The message is sent once a subscriber has matched (bounded by `wait_s`): a volatile message sent
before discovery would reach nobody, and no subscriber at all is an error naming the topic.
"""
from __future__ import annotations

import math
import re

_SEQUENCE = re.compile(r"^sequence<(.+?)(?:, ?\d+)?>$")   # sequence<T>, sequence<T, 5>
_FLOATS = ("float", "double")
_INTS = ("byte", "octet", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64")


def _parse_field_type(field_type: str) -> tuple[str, bool]:
    """(element type, is it a sequence or array?) of a get_fields_and_field_types() entry, e.g.
    'sequence<diagnostic_msgs/KeyValue>' -> ('diagnostic_msgs/KeyValue', True), 'double[9]' ->
    ('double', True), 'string<=8' -> ('string', False)."""
    match = _SEQUENCE.match(field_type)
    element = match.group(1) if match else field_type.split("[")[0]
    return element.split("<=")[0], bool(match) or "[" in field_type


def _message_class_of(short_type: str):
    """'pkg/Type' (the form get_fields_and_field_types uses) -> the class."""
    from lcb_ros.runtime.topic_tools import message_class

    pkg, name = short_type.split("/")
    return message_class(f"{pkg}/msg/{name}")


def _scalar(value, base: str, where: str):
    """value checked (and ints widened to float) for a field of ROS type `base`: rclpy's own
    setters check nothing unless ROS_PYTHON_CHECK_FIELDS is set."""
    if base in _FLOATS:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif base in ("string", "wstring"):
        ok = isinstance(value, str)
    elif base == "boolean":
        ok = isinstance(value, bool)
    elif base in _INTS:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = True
    if not ok:
        raise ValueError(f"{where} is a {base} field, got {value!r}")
    return value


def fill_message(msg, values, where: str = ""):
    """Set `msg`'s fields from a YAML-loaded mapping (nested for nested messages, lists for
    sequences); fields not given keep their defaults. ValueError naming the field on a bad one.
    Integers are accepted for float fields, as in YAML `{x: 1}`; a string field takes only a
    string (quote numbers: `{data: '3'}`)."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise ValueError(f"{where or type(msg).__name__}: expected a mapping of fields, got {values!r}")
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        at = f"{where}.{name}" if where else name
        if name not in fields:
            raise ValueError(f"{type(msg).__name__} has no field {at!r}; its fields: {sorted(fields)}")
        field_type = fields[name]
        current = getattr(msg, name)
        if hasattr(current, "get_fields_and_field_types"):
            fill_message(current, value, at)
            continue
        element, many = _parse_field_type(field_type)
        if many and not isinstance(value, list):
            raise ValueError(f"{at} is a {field_type} field, got {value!r}")
        if "/" in element:    # messages
            cls = _message_class_of(element)
            value = [fill_message(cls(), v, f"{at}[{i}]") for i, v in enumerate(value)]
        elif many:
            value = [_scalar(v, element, f"{at}[{i}]") for i, v in enumerate(value)]
        else:
            value = _scalar(value, element, at)
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ValueError(f"{at} ({field_type}): cannot take {value!r} ({exc})") from None
    return msg


def resolve_type(topic: str, type_name: str | None):
    """(topic name, type name, QoS) for a topic: the contract's entry, else `type_name` with STATE."""
    from lcb_msgs_py import qos
    from lcb_msgs_py import topics as contract

    entry = contract.lookup(topic)
    if entry is not None:
        if type_name and type_name != entry.type_name:
            raise ValueError(f"topic {entry.name!r} carries {entry.type_name} by the contract, not {type_name!r}")
        return entry.name, entry.type_name, contract.qos_for(entry)
    if not type_name:
        raise ValueError(f"topic {topic!r} is not in the runtime's contract: give its --type (pkg/msg/Type)")
    return topic, type_name, qos.STATE


def topic_pub(topic: str, values_yaml: str, type_name: str | None = None, times: int = 1, rate_hz: float = 1.0,
              wait_s: float = 5.0) -> int:
    """Publish the YAML message `times` times at `rate_hz`, after a subscriber matched."""
    import yaml

    from lcb_ros.runtime import topic_tools

    if times < 1:
        raise ValueError(f"--times must be >= 1, got {times!r}")
    for name, value in (("--rate", rate_hz), ("--wait", wait_s)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive number, got {value!r}")
    name, type_name, profile = resolve_type(topic, type_name)
    try:
        values = yaml.safe_load(values_yaml)
    except yaml.YAMLError as exc:
        raise ValueError(f"message {values_yaml!r} is not YAML: {exc}") from None
    msg = fill_message(topic_tools.message_class(type_name)(), values)

    def body():
        g = topic_tools.ToolGraph("lcb_topic_pub")
        try:
            pub = g.node.create_publisher(type(msg), name, profile)
            waited = 0.0
            while pub.get_subscription_count() == 0 and waited < wait_s and g.rclpy.ok():
                g.spin_for(0.1)
                waited += 0.1
            if pub.get_subscription_count() == 0:
                raise ValueError(f"no subscriber on {g.node.resolve_topic_name(name)!r} after {wait_s:g} s "
                                 f"(is ROS_DOMAIN_ID the same as the nodes'?)")
            # discovery is two-sided: the subscriber may match this writer a moment after this side
            # matched it, and a volatile message sent in between would reach nobody
            g.spin_for(0.3)
            for i in range(times):
                pub.publish(msg)
                print(f"publishing #{i + 1}: {topic_tools.to_plain(msg)}", flush=True)
                # between repeats, and after the last so a reliable message is delivered
                g.spin_for(1.0 / rate_hz if i + 1 < times else 0.5)
        finally:
            g.close()
        return 0
    return topic_tools.run_tool(body)
