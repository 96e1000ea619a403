"""Environment for a private ROS graph: its own DDS domain, discovery kept on this host.

Several engineers (and CI jobs) run ROS tests on one machine at once; each test session and each
`lcb demo` picks its own ROS_DOMAIN_ID so their graphs never see each other.
"""
from __future__ import annotations

import os

# Fast DDS maps domain d to UDP ports 7400 + 250 d + ...; ids above 232 overflow the port range.
MAX_DOMAIN_ID = 232


def pick_domain_id(seed: int | None = None, low: int = 100, high: int = 200) -> int:
    """A domain id in [low, high) derived from `seed` (default: this pid), so concurrent
    processes get different ids with high probability and reruns are reproducible."""
    if not 0 <= low < high <= MAX_DOMAIN_ID + 1:
        raise ValueError(f"domain id range [{low}, {high}) must lie within [0, {MAX_DOMAIN_ID}]")
    seed = os.getpid() if seed is None else seed
    return low + seed % (high - low)


def private_graph_env(domain_id: int) -> dict[str, str]:
    """Variables that isolate a ROS graph: pass them to children and set them before rclpy.init."""
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"ROS_DOMAIN_ID must be in [0, {MAX_DOMAIN_ID}], got {domain_id!r}")
    return {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
