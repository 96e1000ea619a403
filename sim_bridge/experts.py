"""Scripted experts: privileged-state pushing controllers for every task family.

    expert = make_expert(env.task_info.family); expert.reset(env); action = expert.act(env)

A push has two phases. Approach: the effector travels (A* around every block, the pushed one
included) to a pre-push point behind the block, on the far side from where the block should go.
Push: the effector aims just past the block's rear contact point, along the push direction, so
the block is driven forward and lateral drift is corrected. The block's own route is planned
with A* around the other blocks, so blocks go around obstacles rather than through them; the
push direction is towards the next waypoint of that route.

Routes (`make_expert(family, routes=...)`): "all" plans around every block on the table (the
oracle numbers of docs/simulator.md); "named" plans only around the blocks the task names (the
one pushed, its target or neighbours), so the action depends on what the instruction is about
and not on the six bystanders. That is the expert the policy imitates: with "all", a policy that
sees the named block and goal perfectly still cannot predict the detours (normalised BC error
0.22 vs 0.016 with the three nearest bystanders as extra input, in a point-input probe); with
"named" the experts still succeed on >= 0.975 of LT5 episodes (benchmarks/results/sim_oracle*.md).
"""
from __future__ import annotations

import numpy as np

from sim_bridge import constants as C
from sim_bridge.env_types import SceneState
from sim_bridge.planning import plan_path, segment_clear
from sim_bridge.tasks.base import reachable
from sim_bridge.tasks.higher import corner_center

EFFECTOR_CLEARANCE = 0.045  # effector centre kept this far from block centres while travelling
BLOCK_CLEARANCE = 0.055  # pushed block's route kept this far from other blocks
PRE_PUSH = 0.065  # pre-push point distance behind the block centre
CONTACT = 0.03  # effector centre to block centre at contact (effector radius + half block)
TRAVEL_STEP = 0.06  # per-step effector motion while travelling
PUSH_STEP = 0.02  # per-step push advance (0.2 m/s: a 10 g block barely slides after contact)
LOOKAHEAD = 0.10  # the push direction looks this far along the block's route
# The pushed block's route keeps inside this box: beyond it the effector (confined to the board)
# could no longer get behind the block to push it back.
PUSHABLE_BOX = ((C.X_MIN + 0.04, C.X_MAX - 0.04), (C.Y_MIN + 0.04, C.Y_MAX - 0.04))
SLOT_OFFSET = 0.035  # sort: the two blocks of a colour sit this far either side of the corner centre
SLOT_INWARD = 0.02  # sort: slots sit this far inside the corner centre, away from the board edges


def _unit(v) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return np.asarray(v, float) / n if n > 1e-9 else np.array([1.0, 0.0])


def _on_board(xy, margin: float = 0.0) -> np.ndarray:
    return np.array([np.clip(xy[0], C.X_MIN + margin, C.X_MAX - margin),
                     np.clip(xy[1], C.Y_MIN + margin, C.Y_MAX - margin)])


ROUTES = ("all", "named")


def named_blocks(task) -> set[str]:
    """Blocks a task's instruction is about: the pushed one, its target or the ones to leave."""
    names = {task.block, getattr(task, "other", None), *getattr(task, "fixed", ()), *getattr(task, "avoid", ())}
    return {n for n in names if n is not None}


class PushExpert:
    """Pushes one block towards a goal point; subclasses say which block, where, and how gently."""

    family = ""
    gentle = False  # slow down near the goal (families that fail on overshoot)
    named_only = True  # routes="named" applies (sort names every block: it keeps "all")

    def __init__(self, routes: str = "all"):
        if routes not in ROUTES:
            raise ValueError(f"routes must be one of {ROUTES}, got {routes!r}")
        self.routes = routes

    def reset(self, env) -> None:
        self.pushing = False

    def goal(self, env, state):
        """(block to move, goal xy); block None = nothing left to do."""
        return env.task.block, env.task.target_xy(state)

    def act(self, env) -> np.ndarray:
        state = env.state()
        block, goal = self.goal(env, state)
        if block is None:
            return np.zeros(2, np.float32)
        target = self.push_target(self.route_state(env, state), block, np.asarray(goal, float), env)
        action = np.clip(target - state.effector_target_xy, -C.MAX_DELTA, C.MAX_DELTA)
        return action.astype(np.float32)

    def route_state(self, env, state):
        """The state routes are planned in: every block, or only the named ones."""
        if self.routes == "all" or not self.named_only:
            return state
        keep = named_blocks(env.task)
        return SceneState(blocks={n: xy for n, xy in state.blocks.items() if n in keep},
                          effector_xy=state.effector_xy, effector_target_xy=state.effector_target_xy,
                          step=state.step)

    def push_target(self, state, block, goal, env) -> np.ndarray:
        b, e = state.xy(block), state.effector_xy
        others = [(xy, BLOCK_CLEARANCE) for n, xy in state.blocks.items()
                  if n != block and n not in self.route_exclusions(env)]
        route = plan_path(b, goal, others, box=PUSHABLE_BOX)
        way = route[0]
        to_goal = float(np.linalg.norm(goal - b))
        if np.linalg.norm(way - b) > LOOKAHEAD:
            way = b + LOOKAHEAD * _unit(way - b)
        direction = self.feasible_direction(state, block, _unit(way - b))
        rel = e - b
        along, lateral = float(rel @ direction), float(rel @ np.array([-direction[1], direction[0]]))
        lateral_ok = abs(lateral) < (0.02 if self.pushing else 0.012)
        self.pushing = lateral_ok and -0.09 < along < -0.015
        if self.pushing:
            speed = PUSH_STEP
            if self.gentle:
                speed = float(np.clip(0.5 * to_goal, 0.004, PUSH_STEP))
            # forward at push speed, and back onto the line through the block centre
            perp = np.array([-direction[1], direction[0]])
            return _on_board(e + direction * speed - perp * 0.7 * lateral)
        pre = _on_board(b - direction * PRE_PUSH)
        return self.travel(state, pre, exclude=())

    def route_exclusions(self, env) -> tuple[str, ...]:
        return ()

    def feasible_direction(self, state, block, direction) -> np.ndarray:
        """The push direction closest to `direction` whose pre-push point the effector can reach."""
        b = state.xy(block)
        others = [xy for n, xy in state.blocks.items() if n != block]
        for angle in (0, 20, -20, 40, -40, 60, -60, 90, -90):
            rad = np.deg2rad(angle)
            rot = np.array([[np.cos(rad), -np.sin(rad)], [np.sin(rad), np.cos(rad)]])
            d = rot @ direction
            pre = b - d * PRE_PUSH
            on_board = np.allclose(_on_board(pre), pre)
            if on_board and all(np.linalg.norm(pre - q) > EFFECTOR_CLEARANCE for q in others):
                return d
        return direction

    def travel(self, state, point, exclude=()) -> np.ndarray:
        """Next effector target on an A* route to `point` that stays clear of the blocks."""
        e = state.effector_xy
        obstacles = [(xy, EFFECTOR_CLEARANCE) for n, xy in state.blocks.items() if n not in exclude]
        way = plan_path(e, point, obstacles)[0]
        step = way - e
        if np.linalg.norm(step) > TRAVEL_STEP:
            step = TRAVEL_STEP * _unit(step)
        return _on_board(e + step)


class BlockToBlockExpert(PushExpert):
    family = "block_to_block"

    def route_exclusions(self, env):
        return (env.task.other,)


class ReasoningExpert(BlockToBlockExpert):
    family = "reasoning"


class AbsoluteExpert(PushExpert):
    family = "block_to_absolute_location"

    def goal(self, env, state):
        # Spots on the board edge: aim at the nearest point a block can be pushed to.
        spot = np.asarray(env.task.target_xy(state))
        return env.task.block, _on_board(spot, margin=0.02)


class RelativeExpert(PushExpert):
    family = "block_to_relative_location"


class NextToExpert(PushExpert):
    family = "block_next_to_block"
    gentle = True


class SeparateExpert(PushExpert):
    family = "separate"
    gentle = True


class PointExpert(PushExpert):
    family = "point_to_block"

    def act(self, env) -> np.ndarray:
        state = self.route_state(env, env.state())
        block = env.task.block
        b, e = state.xy(block), state.effector_xy
        stop = b - _unit(b - e) * 0.035  # just short of the block: pointing, not pushing
        if segment_clear(e, stop, [(xy, EFFECTOR_CLEARANCE) for n, xy in state.blocks.items() if n != block]):
            step = stop - e
            target = _on_board(e + (step if np.linalg.norm(step) < TRAVEL_STEP else TRAVEL_STEP * _unit(step)))
        else:
            target = self.travel(state, stop, exclude=(block,))
        return np.clip(target - state.effector_target_xy, -C.MAX_DELTA, C.MAX_DELTA).astype(np.float32)


class SortExpert(PushExpert):
    family = "sort"
    named_only = False

    def goal(self, env, state):
        task = env.task
        # "Placed" is the task's own rule, so the block pushed is the sub-goal the episode records
        # as its low-level instruction. A tighter expert threshold (0.06 m, until this was changed)
        # kept pushing blocks the task already counted as in, under the next block's instruction:
        # a fifth of sort frames named a block the expert was not moving (policy_label_fit_sort.md).
        for block in task.order:
            corner = task.assignment[block.split()[0]]
            if task.block_in_corner(state, block, corner):
                continue
            if not reachable(state.xy(block)):
                continue  # beyond the board edge: cannot be pushed back; sort the others
            return block, self.slot(task, block, corner)
        return None, None

    @staticmethod
    def slot(task, block, corner) -> np.ndarray:
        centre = corner_center(corner)
        inward = _unit(np.asarray(C.BOARD_CENTER) - np.asarray(C.CORNERS[corner]))
        side = np.array([-inward[1], inward[0]])
        group = [n for n in task.order if n.split()[0] == block.split()[0]]
        sign = 1.0 if group.index(block) == 0 else -1.0
        return centre + SLOT_INWARD * inward + sign * SLOT_OFFSET * side


def goal_points(expert: PushExpert, env) -> np.ndarray:
    """(4,) float32: table xy of the block the expert is moving and of where it is taking it, the
    policy's auxiliary goal target. NaN when there is none (pointing; a finished sort)."""
    if isinstance(expert, PointExpert):
        state = env.state()
        return np.concatenate([state.xy(env.task.block), state.xy(env.task.block)]).astype(np.float32)
    state = env.state()
    block, goal = expert.goal(env, state)
    if block is None:
        return np.full(4, np.nan, np.float32)
    return np.concatenate([state.xy(block), np.asarray(goal, float)]).astype(np.float32)


EXPERTS = {cls.family: cls for cls in (
    BlockToBlockExpert, AbsoluteExpert, RelativeExpert, NextToExpert, SeparateExpert, PointExpert,
    ReasoningExpert, SortExpert)}


def make_expert(family: str, routes: str = "all") -> PushExpert:
    if family not in EXPERTS:
        raise ValueError(f"unknown family {family!r}; valid: {', '.join(C.FAMILIES)}")
    return EXPERTS[family](routes)
