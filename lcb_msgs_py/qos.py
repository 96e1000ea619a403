"""Named QoS profiles: one per kind of traffic, chosen once here so every node and tool agrees.

| name | reliability | durability | history | why |
|---|---|---|---|---|
| SENSOR | best effort | volatile | keep last 5 | camera frames: a late frame is worth less than the next one |
| LATCHED | reliable | transient local | keep last 1 | latent, instruction, reply: a late or restarted subscriber gets the newest |
| STATE | reliable | volatile | keep last 10 | per-step streams (pose, status, actions): every step counts |
| COMMAND | reliable | volatile | keep last 10 | episode start requests |
| CLOCK | reliable | volatile | keep last 1 | /clock; compatible with rclpy's best-effort /clock subscriber |

The latent profile also carries a deadline (`latent_qos(deadline_s)`), so a silent planner is
noticed by the DDS layer on both sides (deadline-missed events) without any extra heartbeat
topic. DDS deadlines run on the wall clock, not ROS time: with `real_time_factor > 1` the same
sim-time planner period is shorter in wall time, so a wall-time deadline stays conservative.
"""
from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

SENSOR = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
STATE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
COMMAND = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
CLOCK = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)

PROFILES = {"SENSOR": SENSOR, "LATCHED": LATCHED, "STATE": STATE, "COMMAND": COMMAND, "CLOCK": CLOCK}

# Default wall-clock deadline of the latent topic: the planner re-plans every 40 steps at 10 Hz
# (4 s of sim time); 10 s of silence means it is stuck or gone.
DEFAULT_LATENT_DEADLINE_S = 10.0


def latent_qos(deadline_s: float = DEFAULT_LATENT_DEADLINE_S) -> QoSProfile:
    """LATCHED plus a deadline; 0 disables the deadline.

    Publisher and subscriber must use the same value (or the subscriber a larger one): DDS
    refuses to match an offered deadline longer than the requested one.
    """
    if not deadline_s >= 0.0:
        raise ValueError(f"latent deadline must be >= 0 seconds, got {deadline_s!r}")
    profile = QoSProfile(
        history=LATCHED.history, depth=LATCHED.depth,
        reliability=LATCHED.reliability, durability=LATCHED.durability)
    if deadline_s > 0.0:
        profile.deadline = Duration(nanoseconds=int(round(deadline_s * 1e9)))
    return profile


def by_name(name: str) -> QoSProfile:
    """The profile called `name` (one of PROFILES), e.g. for tools that take a --qos option."""
    try:
        return PROFILES[name.upper()]
    except KeyError:
        raise ValueError(f"unknown QoS profile {name!r}; valid: {sorted(PROFILES)}") from None
