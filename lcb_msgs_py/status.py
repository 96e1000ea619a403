"""Task status, episode-start requests and /diagnostics helpers.

Task status is a diagnostic_msgs/DiagnosticArray (a standard type with a header) holding one
DiagnosticStatus named "task" whose key/values are the episode's state. `ros2 topic echo
task/status` reads like a form, and the recorder and `lcb data from-bags` parse it back with
`status_from_msg`.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from lcb_msgs_py.codecs import MalformedMessage, ns_to_stamp, stamp_to_ns

TASK_STATUS_NAME = "task"
LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


@dataclass(frozen=True)
class TaskStatus:
    """State of the running episode after `step` control steps."""

    episode: int                 # episode id, counts resets of this sim bridge from 0
    family: str                  # task family (sim_bridge.constants.FAMILIES)
    seed: int                    # seed the episode was reset with
    instruction: str             # the request as given to the planner
    low_level_instruction: str   # current ground-truth sub-goal
    stage: str                   # start | regular | transition | stop
    step: int                    # control steps taken in this episode
    success: bool                # task solved
    done: bool                   # episode over (success or step limit)
    clip_count: int              # actions clipped so far in this episode


_INT_FIELDS = ("episode", "seed", "step", "clip_count")
_BOOL_FIELDS = ("success", "done")


def status_to_msg(status: TaskStatus, stamp_ns: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    entry = DiagnosticStatus(level=DiagnosticStatus.OK, name=TASK_STATUS_NAME,
                             message=status.instruction, hardware_id="sim_bridge")
    entry.values = [KeyValue(key=f.name, value=_format(getattr(status, f.name))) for f in fields(TaskStatus)]
    msg.status = [entry]
    return msg


def _format(value) -> str:
    return ("true" if value else "false") if isinstance(value, bool) else str(value)


def status_from_msg(msg: DiagnosticArray) -> tuple[TaskStatus, int]:
    """DiagnosticArray -> (TaskStatus, stamp_ns), or MalformedMessage('task_status')."""
    entries = [s for s in msg.status if s.name == TASK_STATUS_NAME]
    if len(entries) != 1:
        raise MalformedMessage("task_status", f"expected one status named {TASK_STATUS_NAME!r}, "
                               f"got names {[s.name for s in msg.status]}")
    values = {kv.key: kv.value for kv in entries[0].values}
    kwargs = {}
    for f in fields(TaskStatus):
        if f.name not in values:
            raise MalformedMessage("task_status", f"missing key {f.name!r}; have {sorted(values)}")
        raw = values[f.name]
        if f.name in _INT_FIELDS:
            try:
                kwargs[f.name] = int(raw)
            except ValueError:
                raise MalformedMessage("task_status", f"{f.name}={raw!r} is not an integer") from None
        elif f.name in _BOOL_FIELDS:
            if raw not in ("true", "false"):
                raise MalformedMessage("task_status", f"{f.name}={raw!r} is not true/false")
            kwargs[f.name] = raw == "true"
        else:
            kwargs[f.name] = raw
    if kwargs["step"] < 0:
        raise MalformedMessage("task_status", f"step={kwargs['step']} is negative")
    return TaskStatus(**kwargs), stamp_to_ns(msg.header.stamp)


def parse_task_start(text: str, families) -> tuple[str, int | None]:
    """'FAMILY [SEED]' (a task/start message) -> (family, seed or None)."""
    parts = text.split()
    if not 1 <= len(parts) <= 2:
        raise MalformedMessage("task_start", f"expected 'FAMILY [SEED]', got {text!r}")
    family = parts[0]
    if family not in families:
        raise MalformedMessage("task_start", f"unknown family {family!r}; valid: {sorted(families)}")
    seed = None
    if len(parts) == 2:
        try:
            seed = int(parts[1])
        except ValueError:
            raise MalformedMessage("task_start", f"seed {parts[1]!r} is not an integer") from None
        if seed < 0:
            raise MalformedMessage("task_start", f"seed {seed} is negative")
    return family, seed


def diagnostic_status(name: str, values: dict, level: str = "ok", message: str = "",
                      hardware_id: str = "") -> DiagnosticStatus:
    """One /diagnostics entry; floats are printed with 4 significant digits."""
    if level not in LEVELS:
        raise ValueError(f"unknown diagnostic level {level!r}; valid: {sorted(LEVELS)}")
    entry = DiagnosticStatus(level=LEVELS[level], name=name, message=message, hardware_id=hardware_id)
    entry.values = [KeyValue(key=str(k), value=f"{v:.4g}" if isinstance(v, float) else _format(v))
                    for k, v in values.items()]
    return entry


def diagnostic_array(stamp_ns: int, statuses) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.status = list(statuses)
    return msg


def diagnostic_values(entry: DiagnosticStatus) -> dict[str, str]:
    """key -> value of one /diagnostics entry (for tests and tools)."""
    return {kv.key: kv.value for kv in entry.values}
