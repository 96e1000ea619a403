"""PushingEnv core: observation contract, action validation, clipping, determinism."""
import numpy as np
import pytest

from sim_bridge import constants as C
from sim_bridge.oracle import run_expert_episode
from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig


@pytest.fixture(scope="module")
def env():
    e = PushingEnv(PushingEnvConfig(num_blocks=8))
    yield e
    e.close()


def test_reset_observation_contract(env):
    obs = env.reset(seed=3, family="block_to_block")
    assert obs.rgb.shape == (180, 320, 3) and obs.rgb.dtype == np.uint8
    assert obs.effector_xy.shape == (2,) and obs.effector_xy.dtype == np.float32
    assert obs.effector_target_xy.shape == (2,)
    assert obs.instruction == env.task_info.instruction == obs.low_level_instruction
    assert obs.stage == "start" and obs.step == 0
    assert len(env.block_positions()) == 8
    for x, y in env.block_positions().values():
        assert C.SAMPLE_X_MIN - 0.01 <= x <= C.SAMPLE_X_MAX + 0.01
        assert C.SAMPLE_Y_MIN - 0.01 <= y <= C.SAMPLE_Y_MAX + 0.01
    assert "the red moon is at the" in env.describe_scene()


def test_step_moves_target_and_reports(env):
    obs = env.reset(seed=4, family="block_to_block")
    start = obs.effector_target_xy.copy()
    obs, reward, done, info = env.step(np.array([0.03, -0.02]))
    np.testing.assert_allclose(obs.effector_target_xy, start + [0.03, -0.02], atol=1e-6)
    assert np.linalg.norm(obs.effector_xy - obs.effector_target_xy) < 0.01  # effector tracks its target
    assert info["clipped"] is False and info["clip_count"] == 0 and info["step"] == 1
    assert obs.stage == "regular" and reward == 0.0 and not done


def test_clipping_is_counted_and_target_stays_on_board(env):
    env.reset(seed=5, family="block_to_block")
    for k in range(8):
        obs, _, _, info = env.step(np.array([-0.5, 0.0]))
        assert info["clipped"] is True and info["clip_count"] == k + 1
    assert obs.effector_target_xy[0] == pytest.approx(C.X_MIN)


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([0.0, np.inf]),
                                 np.zeros(3), np.zeros((1, 2))])
def test_bad_action_raises_naming_value(env, bad):
    env.reset(seed=0, family="block_to_block")
    with pytest.raises(ValueError) as err:
        env.step(bad)
    assert "action" in str(err.value) and (str(bad.shape) in str(err.value) or "nan" in str(err.value) or "inf" in str(err.value))


def test_unknown_family_lists_valid(env):
    with pytest.raises(ValueError, match="block_to_block.*sort"):
        env.reset(seed=0, family="stack_blocks")


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="5"):
        PushingEnvConfig(num_blocks=5)
    with pytest.raises(ValueError, match="-1"):
        PushingEnvConfig(image_width=-1)


def test_same_seed_same_scene_instruction_and_expert_trajectory(env):
    a = run_expert_episode(env, "block_to_block", 11, record=True)
    blocks_a = env.block_positions()
    other = PushingEnv(PushingEnvConfig(num_blocks=8))
    other.reset(seed=99, family="separate")  # different history in the other env
    b = run_expert_episode(other, "block_to_block", 11, record=True)
    assert a.instruction == b.instruction
    np.testing.assert_array_equal(np.stack(a.actions), np.stack(b.actions))
    np.testing.assert_array_equal(a.frames[0], b.frames[0])
    assert blocks_a == other.block_positions()
    c = run_expert_episode(env, "block_to_block", 12)
    assert c.instruction != a.instruction or c.task_goal != a.task_goal
    other.close()


def test_block_to_block_expert_succeeds_and_stops(env):
    rec = run_expert_episode(env, "block_to_block", 2, record=True)
    assert rec.success and rec.steps < C.MAX_EPISODE_STEPS
    with pytest.raises(RuntimeError):
        env.step(np.zeros(2))  # episode is over


def test_camera_orientation(env):
    """Image-up is -x, image-right is +y: the effector's pixel moves accordingly."""
    def effector_pixel(obs):
        white = (obs.rgb.min(axis=2) > 235)  # the effector is the only near-white object
        rows, cols = np.nonzero(white)
        return rows.mean(), cols.mean()
    env.reset(seed=6, family="block_to_block")
    env.step(np.array([0.0, 0.0]))
    r0, c0 = effector_pixel(env.step(np.zeros(2))[0])
    r1, c1 = effector_pixel(env.step(np.array([-0.05, 0.0]))[0])  # up = -x
    assert r1 < r0 - 3
    r2, c2 = effector_pixel(env.step(np.array([0.0, 0.05]))[0])  # right = +y
    assert c2 > c1 + 3


def test_coarse_locations():
    from sim_bridge.pushing_env import coarse_location

    assert coarse_location((0.16, -0.30)) == "top left"
    assert coarse_location((0.375, 0.0)) == "center"
    assert coarse_location((0.58, 0.0)) == "bottom"
    assert coarse_location((0.40, 0.25)) == "right"


def test_footprint_overlap_test():
    from sim_bridge.block_shapes import footprint_polygon, polygons_overlap

    a = footprint_polygon("cube", (0.3, 0.0), 0.0)
    assert polygons_overlap(a, footprint_polygon("cube", (0.3, 0.039), 0.0))
    assert not polygons_overlap(a, footprint_polygon("cube", (0.3, 0.041), 0.0))
    assert polygons_overlap(a, footprint_polygon("cube", (0.3, 0.045), np.pi / 4))  # corner pokes in
    moon = footprint_polygon("moon", (0.3, 0.0), 0.0)  # 0.053 long along x
    assert polygons_overlap(moon, footprint_polygon("cube", (0.3 + 0.045, 0.0), 0.0))
    assert not polygons_overlap(moon, footprint_polygon("cube", (0.3 + 0.048, 0.0), 0.0))


def test_reset_blocks_do_not_overlap(env):
    from sim_bridge.block_shapes import footprint_polygon, polygons_overlap

    for seed in range(5):
        env.reset(seed=seed, family="separate")
        polys = [footprint_polygon(n.split()[1], env.scene.block_xy(n), env.scene.block_yaw(n))
                 for n in env.block_names]
        for i in range(len(polys)):
            for j in range(i):
                assert not polygons_overlap(polys[i], polys[j]), (seed, i, j)
