"""Panda success checks: each just inside and just outside its threshold (pure, no pybullet)."""
import numpy as np
import pytest

from sim_bridge.panda.state import BlockState, SceneState
from sim_bridge.panda.tasks import (CATEGORIES, DRAWER_DISTANCE, LIFT_HEIGHT, PUSH_DISTANCE, ROTATE_ANGLE,
                                    SLIDER_DISTANCE, TASK_NAMES, make_task)

EPS = 1e-3


def block(x=0.5, y=0.0, z=0.025, yaw=0.0, roll=0.0, pitch=0.0, contacts=("table",)):
    return BlockState(np.array([x, y, z]), np.array([roll, pitch, yaw]), frozenset(contacts))


def scene(red=None, blue=None, pink=None, **fixtures):
    values = dict(drawer=0.0, slider=0.0, button=0.0, switch=0.0, led=False, light=False)
    values.update(fixtures)
    blocks = {"red": red or block(), "blue": blue or block(y=0.1), "pink": pink or block(y=-0.1)}
    return SceneState(blocks=blocks, **values)


def test_task_set_covers_the_issue():
    assert len(TASK_NAMES) >= 16 and len(CATEGORIES) >= 8
    with pytest.raises(ValueError, match="'fly_away'"):
        make_task("fly_away")


@pytest.mark.parametrize("direction,sign", [("left", 1), ("right", -1)])
def test_push_threshold_and_surface_contact(direction, sign):
    task = make_task(f"push_red_block_{direction}")
    start = scene()
    assert task.success(start, scene(red=block(y=sign * (PUSH_DISTANCE + EPS))))
    assert not task.success(start, scene(red=block(y=sign * (PUSH_DISTANCE - EPS))))
    assert not task.success(start, scene(red=block(y=-sign * (PUSH_DISTANCE + EPS))))  # wrong way
    assert not task.success(start, scene(red=block(y=sign * 0.2, contacts=("gripper",))))  # carried


def test_lift_height_and_only_gripper_touching():
    task = make_task("lift_blue_block")
    start = scene()
    up = 0.025 + LIFT_HEIGHT
    assert task.success(start, scene(blue=block(y=0.1, z=up + EPS, contacts=("gripper",))))
    assert not task.success(start, scene(blue=block(y=0.1, z=up - EPS, contacts=("gripper",))))
    assert not task.success(start, scene(blue=block(y=0.1, z=up + EPS, contacts=("gripper", "red"))))
    assert not task.success(start, scene(blue=block(y=0.1, z=up + EPS, contacts=())))  # thrown, not held


def test_rotate_angle_tilt_and_shift():
    task = make_task("rotate_pink_block_left")
    start = scene(pink=block(y=-0.1, yaw=3.0))  # crosses the ±pi wrap: +60° from 3.0 rad is -2.236
    turned = 3.0 + ROTATE_ANGLE
    assert task.success(start, scene(pink=block(y=-0.1, yaw=turned + EPS - 2 * np.pi)))
    assert not task.success(start, scene(pink=block(y=-0.1, yaw=turned - EPS)))
    assert not task.success(start, scene(pink=block(y=-0.1, yaw=3.0 - ROTATE_ANGLE - EPS)))  # turned right
    tilted = np.deg2rad(30) + EPS
    assert not task.success(start, scene(pink=block(y=-0.1, yaw=turned + 0.1, roll=tilted)))
    assert task.success(start, scene(pink=block(y=-0.1 + 0.10 - EPS, yaw=turned + 0.1)))
    assert not task.success(start, scene(pink=block(y=-0.1 + 0.10 + EPS, yaw=turned + 0.1)))


@pytest.mark.parametrize("name,field,distance,sign", [
    ("open_drawer", "drawer", DRAWER_DISTANCE, 1), ("close_drawer", "drawer", DRAWER_DISTANCE, -1),
    ("move_slider_left", "slider", SLIDER_DISTANCE, 1), ("move_slider_right", "slider", SLIDER_DISTANCE, -1),
])
def test_joint_tasks_need_the_distance(name, field, distance, sign):
    task = make_task(name)
    base = 0.0 if sign > 0 else 0.2 if field == "drawer" else 0.26
    start = scene(**{field: base})
    assert task.success(start, scene(**{field: base + sign * (distance + EPS)}))
    assert not task.success(start, scene(**{field: base + sign * (distance - EPS)}))


@pytest.mark.parametrize("name,field,turn_on", [
    ("turn_on_led", "led", True), ("turn_off_led", "led", False),
    ("turn_on_lightbulb", "light", True), ("turn_off_lightbulb", "light", False),
])
def test_lamps_must_flip_the_asked_way(name, field, turn_on):
    task = make_task(name)
    assert task.success(scene(**{field: not turn_on}), scene(**{field: turn_on}))
    assert not task.success(scene(**{field: not turn_on}), scene(**{field: not turn_on}))
    assert not task.success(scene(**{field: turn_on}), scene(**{field: turn_on}))  # already in that state


def test_place_in_drawer_needs_release():
    task = make_task("place_red_block_in_drawer")
    start = scene(drawer=0.2)
    assert task.success(start, scene(red=block(x=0.4, y=-0.4, contacts=("drawer",)), drawer=0.2))
    assert not task.success(start, scene(red=block(x=0.4, y=-0.4, contacts=("drawer", "gripper")), drawer=0.2))
    assert not task.success(start, scene(red=block(x=0.4, y=-0.4, contacts=("table",)), drawer=0.2))


def test_stack_needs_the_top_block_resting_alone_on_the_base():
    task = make_task("stack_red_block_on_blue_block")
    start = scene()
    blue = block(y=0.1, z=0.0225, contacts=("table", "red"))
    on_top = block(y=0.1, z=0.07, contacts=("blue",))
    assert task.success(start, scene(red=on_top, blue=blue))
    side_by_side = scene(red=block(y=0.05, contacts=("table", "blue")), blue=block(y=0.1, contacts=("table", "red")))
    assert task.success(side_by_side, scene(red=on_top, blue=blue))
    assert not task.success(scene(red=on_top, blue=blue), scene(red=on_top, blue=blue))  # already stacked
    assert not task.success(start, scene(red=block(y=0.1, z=0.07, contacts=("blue", "gripper")), blue=blue))
    assert not task.success(start, scene(red=block(y=0.08, z=0.025, contacts=("blue", "table")), blue=blue))
