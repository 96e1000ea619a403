"""PandaEnv: 7-D action scaling and clipping, bad input, observations, a short expert episode."""
import numpy as np
import pytest

from sim_bridge.panda import constants as C
from sim_bridge.panda.assets import DESK_URDF, desk_urdf
from sim_bridge.panda.env import PandaEnv, PandaEnvConfig, scale_action, validate_action
from sim_bridge.panda.phrasings import PHRASES, phrasings
from sim_bridge.panda.tasks import TASK_NAMES


@pytest.fixture(scope="module")
def env():
    e = PandaEnv(PandaEnvConfig(render=False))
    yield e
    e.close()


def test_action_scaling_and_clipping():
    dpos, deuler, grip, clipped = scale_action(np.array([1.0, -0.5, 0.0, 0.2, 0.0, -1.0, -0.3]))
    np.testing.assert_allclose(dpos, [0.02, -0.01, 0.0])
    np.testing.assert_allclose(deuler, [0.01, 0.0, -0.05])
    assert grip == C.GRIPPER_CLOSE and not clipped
    dpos, deuler, grip, clipped = scale_action(np.array([3.0, 0, 0, 0, -2.0, 0, 0.0]))
    np.testing.assert_allclose(dpos, [0.02, 0, 0])
    np.testing.assert_allclose(deuler, [0, -0.05, 0])
    assert grip == C.GRIPPER_OPEN and clipped


@pytest.mark.parametrize("bad", [np.zeros(6), np.zeros((7, 1)), [0, 0, np.nan, 0, 0, 0, 1], [np.inf] + [0] * 6])
def test_bad_actions_raise_naming_the_value(bad):
    with pytest.raises(ValueError, match="action must"):
        validate_action(bad)


@pytest.mark.parametrize("kwargs,value", [({"static_size": 0}, "0"), ({"task": "dance"}, "'dance'"),
                                          ({"split": "test"}, "'test'"), ({"max_steps": -3}, "-3")])
def test_config_rejects_bad_values(kwargs, value):
    with pytest.raises(ValueError, match=value):
        PandaEnvConfig(**kwargs)


def test_step_moves_target_by_scaled_action_and_reports_clipping(env):
    env.reset(seed=0, task="turn_on_led")
    before = env.target_pos.copy(), env.target_euler.copy()
    obs, _, done, info = env.step(np.array([0.5, 0, -1.0, 0, 0, 1.0, 1.0]))
    np.testing.assert_allclose(env.target_pos - before[0], [0.01, 0, -0.02])
    np.testing.assert_allclose(env.target_euler - before[1], [0, 0, 0.05])
    assert not info["clipped"] and info["clip_count"] == 0
    _, _, _, info = env.step(np.array([0, 5.0, 0, 0, 0, 0, 1.0]))
    assert info["clipped"] and info["clip_count"] == 1
    assert obs.proprio.shape == (C.PROPRIO_DIM,) and obs.proprio.dtype == np.float32
    assert obs.rgb_static is None  # render=False
    with pytest.raises(ValueError, match="unknown panda task 'nope'"):
        env.reset(seed=0, task="nope")


def test_expert_presses_button_and_led_state_changes(env):
    from sim_bridge.panda.oracle import play_expert

    obs = env.reset(seed=3, task="turn_on_led")
    assert not env.state().led and obs.stage == "start"
    ok, steps, obs = play_expert(env, obs)
    assert ok and env.state().led and obs.stage == "stop" and steps < C.MAX_SUBTASK_STEPS
    obs = env.begin_task("turn_off_led")  # chains continue from the current state
    assert obs.stage == "transition" and env.state().led
    ok, _, _ = play_expert(env, obs)
    assert ok and not env.state().led


def test_cameras_have_the_spec_sizes():
    e = PandaEnv(PandaEnvConfig(render=True))
    obs = e.reset(seed=1, task="open_drawer")
    assert obs.rgb_static.shape == (200, 200, 3) and obs.rgb_static.dtype == np.uint8
    assert obs.rgb_gripper.shape == (84, 84, 3)
    assert obs.rgb_static.std() > 10  # a rendered scene, not a blank frame
    e.close()


def test_composited_static_camera_equals_a_direct_render():
    from sim_bridge.panda.oracle import play_expert

    e = PandaEnv(PandaEnvConfig(render=True))
    obs = e.reset(seed=2, task="turn_on_led")
    play_expert(e, obs)  # arm moved, LED changed colour since the background was cached
    np.testing.assert_array_equal(e.scene.render_static(), e.scene.render_static_direct())
    e.close()


def test_committed_desk_urdf_matches_generator():
    assert DESK_URDF.read_text() == desk_urdf()


def test_phrasings_cover_every_task_and_eval_is_disjoint():
    assert set(PHRASES) == set(TASK_NAMES)
    for task in TASK_NAMES:
        train, ev = phrasings(task, "train"), phrasings(task, "eval")
        assert len(train) >= 3 and len(ev) >= 3 and not set(train) & set(ev)
    with pytest.raises(ValueError, match="'dev'"):
        phrasings("open_drawer", "dev")
