"""Plain snapshots of the Panda scene: what success checks, preconditions and experts read.

Kept free of pybullet so the success checks can be tested on hand-made states.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Names that appear in BlockState.contacts besides the other blocks' names.
CONTACT_NAMES = ("table", "gripper", "robot", "drawer", "slide_door", "button", "switch", "fixture")


@dataclass
class BlockState:
    """One block: base position, orientation and what it touches."""

    pos: np.ndarray  # (3,) metres, world frame
    euler: np.ndarray  # (3,) roll pitch yaw, radians (pybullet convention)
    contacts: frozenset = frozenset()  # names from CONTACT_NAMES or block names

    @property
    def yaw(self) -> float:
        return float(self.euler[2])


@dataclass
class SceneState:
    """Privileged state of the whole scene at one instant."""

    blocks: dict  # name -> BlockState
    drawer: float  # drawer joint, metres open (0 closed)
    slider: float  # sliding door joint, metres toward +y ("left") from its rightmost position
    button: float  # button joint, metres depressed
    switch: float  # switch joint, metres toward +y
    led: bool  # LED on
    light: bool  # bulb on
    tcp_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) measured TCP
    tcp_euler: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) measured TCP orientation
    gripper_width: float = 0.0  # metres between the fingers
    step: int = 0  # control steps since the subtask started

    def block(self, name: str) -> BlockState:
        if name not in self.blocks:
            raise ValueError(f"unknown block {name!r}; valid: {', '.join(self.blocks)}")
        return self.blocks[name]


def wrap_angle(angle: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def yaw_change(start_yaw: float, now_yaw: float) -> float:
    """Signed yaw change in (-pi, pi]; positive = counter-clockwise seen from above ("left")."""
    return wrap_angle(now_yaw - start_yaw)
