"""Scripted IK experts for every Panda task (privileged state, same 7-D actions as a policy).

    expert = make_expert(env.task.name); expert.reset(env)
    while not done: obs, r, done, info = env.step(expert.act(env))

An expert is a list of phases computed from the state when the subtask begins: `Move` drives the
commanded target to a TCP pose (at most `speed` of the action range per step) and waits until the
measured TCP is close; `Grip` holds the pose while the fingers open or close. Before any task every
expert releases what it holds (set down if lifted) and rises, so experts chain from any end state.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim_bridge.panda import constants as C
from sim_bridge.panda.state import BlockState, SceneState, wrap_angle
from sim_bridge.panda.tasks import FixtureTask, LiftBlock, PlaceInDrawer, PushBlock, RotateBlock, make_task

Z_SAFE = 0.16  # travel height above everything on the desk
OPEN, CLOSE = C.GRIPPER_OPEN, C.GRIPPER_CLOSE
ROTATE_BY = 1.5  # rad the wrist turns for a rotate task (success needs 60°)


@dataclass
class Move:
    pos: tuple  # TCP target (x, y, z)
    yaw: float  # gripper yaw (roll, pitch stay pointing down)
    grip: float  # gripper command while moving
    speed: float = 1.0  # fraction of the maximal action per step
    tol: float = 0.01  # measured TCP must come this close...
    settle: int = 20  # ...or this many steps pass after the target arrived


@dataclass
class Plan:
    """Compute the task's own phases from the state reached after the prefix (a set-down moves blocks)."""


@dataclass
class Grip:
    grip: float
    steps: int = 12


def _half_turn(yaw: float) -> float:
    """A yaw equivalent for a block symmetric under a half turn, in [-pi/2, pi/2)."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def _extent_y(block: BlockState, name: str) -> float:
    hx, hy = C.BLOCKS[name][0][0] / 2, C.BLOCKS[name][0][1] / 2
    return abs(hx * np.sin(block.yaw)) + abs(hy * np.cos(block.yaw))


def _grasp_z(block: BlockState) -> float:
    return max(float(block.pos[2]), 0.016)


def held_block(state: SceneState) -> str | None:
    for name, b in state.blocks.items():
        if "gripper" in b.contacts and "table" not in b.contacts and "drawer" not in b.contacts:
            below = [o for o in state.blocks if o in b.contacts]
            if not below:
                return name
    return None


class Expert:
    """Plays the phases of one task."""

    def __init__(self, task_name: str):
        self.task = make_task(task_name)
        self.phases: list = []

    def reset(self, env):
        state = env.state()
        self._yaw = float(env.target_euler[2])
        self.phases = self._prefix(state) + [Plan()]
        self._settle = 0
        self._grip_left = None

    # --- phases -----------------------------------------------------------------------------
    def _prefix(self, state: SceneState) -> list:
        keep = getattr(self.task, "block", None) if self.task.uses_held_block else None
        held = held_block(state)
        x, y, z = state.tcp_pos
        phases = []
        if held is not None and held != keep:
            b = state.blocks[held]
            lower = b.pos[2] - C.BLOCKS[held][0][2] / 2 - 0.004  # block bottom to just above the table
            phases += [Move((x, y, z - lower), self._yaw, CLOSE, speed=0.5), Grip(OPEN, 10)]
        elif held is None and state.gripper_width < 0.07:
            phases.append(Grip(OPEN, 10))
        if held is None or held != keep:
            phases.append(Move((x, y, max(z, Z_SAFE)), self._yaw, OPEN, speed=0.7, tol=0.03))
        return phases

    def grasp(self, state: SceneState, name: str, yaw: float) -> list:
        b = state.blocks[name]
        bx, by = b.pos[:2]
        gz = _grasp_z(b)
        return [Move((bx, by, Z_SAFE), yaw, OPEN, tol=0.02), Move((bx, by, gz + 0.05), yaw, OPEN, speed=0.6),
                Move((bx, by, gz), yaw, OPEN, speed=0.4, tol=0.006), Grip(CLOSE, 12)]

    def plan(self, state: SceneState) -> list:
        t = self.task
        if isinstance(t, FixtureTask):
            return getattr(self, f"_plan_{t.field}")(state, t.direction)
        b = state.blocks[t.block]
        yaw = _half_turn(b.yaw)
        if isinstance(t, RotateBlock):  # keep the final wrist angle inside its limits
            if t.direction > 0 and yaw > 0.5:
                yaw -= np.pi
            if t.direction < 0 and yaw < -0.5:
                yaw += np.pi
        bx, by, bz = b.pos
        gz = _grasp_z(b)
        if isinstance(t, LiftBlock):
            return self.grasp(state, t.block, yaw) + [Move((bx, by, gz + 0.12), yaw, CLOSE, speed=0.5, settle=60)]
        if isinstance(t, RotateBlock):
            turned = yaw + t.direction * ROTATE_BY
            return self.grasp(state, t.block, yaw) + [
                Move((bx, by, gz + 0.02), yaw, CLOSE, speed=0.5), Move((bx, by, gz + 0.02), turned, CLOSE, speed=0.6),
                Move((bx, by, gz + 0.004), turned, CLOSE, speed=0.3), Grip(OPEN, 10),
                Move((bx, by, Z_SAFE), turned, OPEN, settle=40)]
        if isinstance(t, PushBlock):
            gap = _extent_y(b, t.block) + C.CLOSED_FINGERS_HALF[0] + 0.015
            sy, ey = by - t.direction * gap, by + t.direction * 0.14
            return [Move((bx, sy, Z_SAFE), np.pi / 2, CLOSE, tol=0.02), Move((bx, sy, 0.018), np.pi / 2, CLOSE, speed=0.6),
                    Move((bx, ey, 0.018), np.pi / 2, CLOSE, speed=0.4), Move((bx, ey, Z_SAFE), np.pi / 2, OPEN, settle=40)]
        # Place in drawer / stack: grasp unless already held, then carry and set down.
        phases, offset = [], gz - (bz - C.BLOCKS[t.block][0][2] / 2)  # TCP height above the block bottom
        if held_block(state) == t.block:
            offset = state.tcp_pos[2] - (bz - C.BLOCKS[t.block][0][2] / 2)
            yaw = float(state.tcp_euler[2])
        else:
            phases = self.grasp(state, t.block, yaw)
        if isinstance(t, PlaceInDrawer):
            inner_front = C.DRAWER_CLOSED_X - state.drawer - C.DRAWER_SIZE[0] / 2 + C.DRAWER_WALL
            tx, ty, bottom = (inner_front + C.CABINET_X[0] - 0.01) / 2, C.DRAWER_Y, 0.012 + 0.015
            place_yaw = yaw
        else:
            base = state.blocks[t.base]
            tx, ty = base.pos[:2]
            bottom = base.pos[2] + C.BLOCKS[t.base][0][2] / 2 + 0.012
            place_yaw = yaw + wrap_angle(_half_turn(base.yaw) - _half_turn(yaw))  # line the blocks up
        return phases + [
            Move((bx, by, Z_SAFE), yaw, CLOSE, speed=0.6, tol=0.02), Move((tx, ty, Z_SAFE), place_yaw, CLOSE, speed=0.6),
            Move((tx, ty, bottom + offset), place_yaw, CLOSE, speed=0.3, tol=0.006), Grip(OPEN, 12),
            Move((tx, ty, Z_SAFE), place_yaw, OPEN, settle=40)]

    def _plan_drawer(self, state, direction):
        front = C.DRAWER_CLOSED_X - state.drawer - C.DRAWER_SIZE[0] / 2
        hx, y, z = front - 0.026, C.DRAWER_Y, 0.035  # closed fingers in the gap behind the handle bar
        end = hx - direction * 0.17
        return [Move((hx, y, Z_SAFE), 0.0, CLOSE, tol=0.02), Move((hx, y, z), 0.0, CLOSE, speed=0.5, tol=0.006),
                Move((end, y, z), 0.0, CLOSE, speed=0.4), Move((end, y, Z_SAFE), 0.0, CLOSE, settle=40)]

    def _plan_slider(self, state, direction):
        ky = C.DOOR_Y0 + state.slider
        x, z = C.DOOR_X - 0.005 - C.KNOB_SIZE[0] + 0.02, C.KNOB_Z  # fingers on the knob's near end
        start = ky - direction * (C.KNOB_SIZE[1] / 2 + C.CLOSED_FINGERS_HALF[1] + 0.015)
        end = ky + direction * 0.20
        return [Move((x, start, Z_SAFE), 0.0, CLOSE, tol=0.02), Move((x, start, z), 0.0, CLOSE, speed=0.5, tol=0.006),
                Move((x, end, z), 0.0, CLOSE, speed=0.4), Move((x, end, Z_SAFE), 0.0, CLOSE, settle=40)]

    def _plan_led(self, state, direction):
        x, y = C.BUTTON_XY
        return [Move((x, y, Z_SAFE), 0.0, CLOSE, tol=0.02), Move((x, y, 0.07), 0.0, CLOSE, speed=0.6),
                Move((x, y, 0.028), 0.0, CLOSE, speed=0.25), Move((x, y, Z_SAFE), 0.0, CLOSE, settle=40)]

    def _plan_light(self, state, direction):
        x = C.SWITCH_XY[0]
        ky = C.SWITCH_XY[1] - C.SWITCH_TRAVEL / 2 + state.switch
        start = ky - direction * (C.SWITCH_KNOB[1] / 2 + C.CLOSED_FINGERS_HALF[0] + 0.012)
        end = ky + direction * 0.08
        return [Move((x, start, Z_SAFE), np.pi / 2, CLOSE, tol=0.02), Move((x, start, 0.035), np.pi / 2, CLOSE, speed=0.5),
                Move((x, end, 0.035), np.pi / 2, CLOSE, speed=0.3), Move((x, end, Z_SAFE), np.pi / 2, CLOSE, settle=40)]

    # --- acting -----------------------------------------------------------------------------
    def waypoint(self, env) -> np.ndarray:
        """(4,) float32 TCP goal (x, y, z, yaw) of the phase the last act() played: a Move's pose, or
        the commanded target while gripping or done. Privileged: datasets record it so a policy can
        learn *where* it is going as an auxiliary target (docs/panda.md)."""
        phase = self.phases[0] if self.phases else None
        if isinstance(phase, Move):
            x, y, z = np.clip(phase.pos, C.TARGET_LOW, C.TARGET_HIGH)
            return np.array([x, y, z, phase.yaw], np.float32)
        return np.r_[env.target_pos, env.target_euler[2]].astype(np.float32)

    def act(self, env) -> np.ndarray:
        """The next 7-D action (zero motion, same grip, once the plan is done)."""
        action = np.zeros(C.ACTION_DIM)
        while self.phases:
            phase = self.phases[0]
            if isinstance(phase, Plan):
                self.phases = self.plan(env.state()) + self.phases[1:]
                continue
            if isinstance(phase, Grip):
                if self._grip_left is None:
                    self._grip_left = phase.steps
                if self._grip_left > 0:
                    self._grip_left -= 1
                    action[6] = phase.grip
                    self._last_grip = phase.grip
                    return action
                self._grip_left = None
                self.phases.pop(0)
                continue
            goal = np.clip(phase.pos, C.TARGET_LOW, C.TARGET_HIGH)  # where the env lets the target go
            delta = goal - env.target_pos
            # Unwrapped on purpose: phase yaws are absolute wrist angles chosen inside the joint range;
            # the shortest way round could wind joint 7 past its limit.
            dyaw = phase.yaw - env.target_euler[2]
            if np.abs(delta).max() > 1e-6 or abs(dyaw) > 1e-6:
                action[:3] = np.clip(delta / C.POSITION_SCALE, -phase.speed, phase.speed)
                action[5] = np.clip(dyaw / C.EULER_SCALE, -phase.speed, phase.speed)
                action[6] = phase.grip
                self._last_grip = phase.grip
                return action
            measured = env.state().tcp_pos
            if np.linalg.norm(measured - goal) > phase.tol and self._settle < phase.settle:
                self._settle += 1
                action[6] = phase.grip
                return action
            self._settle = 0
            self.phases.pop(0)
        action[6] = getattr(self, "_last_grip", OPEN)
        return action


def make_expert(task_name: str) -> Expert:
    """The scripted expert of `task_name` (ValueError for unknown tasks)."""
    return Expert(task_name)
