"""`lcb data from-bags`: a recorded episode becomes a dataset episode the training loaders read."""
import numpy as np
import pytest

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402

from lcb_msgs_py import codecs, status  # noqa: E402
from lcb_ros.bags import EpisodeInfo, EpisodeBagWriter  # noqa: E402
from lcb_ros.cli import main  # noqa: E402

STEP_NS = 100_000_000
T0 = 5 * 10**9


def write_bag(path, steps=6, drop_action_at=(), drop_image_at=(), done=True, family="block_to_block", seed=9):
    """A bag as recorder_node writes it: observation t stamped T0 + t*STEP, action t stamped alike."""
    bag = EpisodeBagWriter(path)
    target = np.array([0.3, 0.0], np.float32)
    actions = []
    for t in range(steps + 1):
        s = T0 + t * STEP_NS
        last = t == steps
        st = status.TaskStatus(episode=2, family=family, seed=seed, instruction="push the red moon to the blue cube",
                               low_level_instruction="push the red moon to the blue cube",
                               stage="start" if t == 0 else "regular", step=t, success=last and done,
                               done=last and done, clip_count=0)
        rgb = np.full((18, 32, 3), t * 10, np.uint8)
        if t not in drop_image_at:
            bag.write("camera/image_raw", "sensor_msgs/msg/Image", s, serialize_message(codecs.image_to_msg(rgb, s)))
        bag.write("ee_pose", "geometry_msgs/msg/PoseStamped", s,
                  serialize_message(codecs.pose_to_msg(target + 0.001, s)))
        bag.write("ee_target", "geometry_msgs/msg/PoseStamped", s, serialize_message(codecs.pose_to_msg(target, s)))
        bag.write("task/status", "diagnostic_msgs/msg/DiagnosticArray", s,
                  serialize_message(status.status_to_msg(st, s)))
        if last:
            break
        a = np.array([0.01 * (t + 1), -0.005], np.float32)
        actions.append(a)
        if t not in drop_action_at:
            bag.write("action", "geometry_msgs/msg/Vector3Stamped", s + 10**6, serialize_message(codecs.action_to_msg(a, s)))
        target = target + a  # what the bridge applies
    bag.close(EpisodeInfo(episode_id=2, family=family, instruction="push", seed=seed, success=done,
                          steps=steps, done=done))
    return np.stack(actions)


def test_bag_converts_to_the_dataset_format(tmp_path, capsys):
    from sim_bridge.dataset import EpisodeDataset

    actions = write_bag(tmp_path / "bags" / "ep_a", drop_action_at=(3,))
    assert main(["data", "from-bags", str(tmp_path / "bags"), "--out", str(tmp_path / "ds"),
                 "--image-size", "16x9"]) == 0
    assert "1 episodes written" in capsys.readouterr().out
    ds = EpisodeDataset(tmp_path / "ds")
    (ep,) = [ds[0]]
    assert (ep.family, ep.seed, ep.success, len(ep)) == ("block_to_block", 9, True, 6)
    assert ep.rgb.shape == (6, 9, 16, 3) and ep.rgb[4].mean() == pytest.approx(40, abs=1)
    # the missing action 3 is recovered from the commanded target's change
    np.testing.assert_allclose(ep.actions, actions, atol=1e-6)
    np.testing.assert_allclose(ep.effector_target_xy[1] - ep.effector_target_xy[0], actions[0], atol=1e-6)
    assert ep.stages[0] == "start" and ep.low_level_instructions[0].startswith("push the red moon")
    assert ep.meta["actions_from_messages"] == 5 and ep.meta["actions_from_target_delta"] == 1
    assert len(ds.step_index()) == 6


def test_unfinished_or_lossy_bags_are_skipped_with_the_reason(tmp_path, capsys):
    write_bag(tmp_path / "bags" / "ep_unfinished", done=False, seed=1)
    write_bag(tmp_path / "bags" / "ep_lossy", drop_image_at=(1, 2), seed=2)
    write_bag(tmp_path / "bags" / "ep_good", seed=3, family="separate")
    assert main(["data", "from-bags", str(tmp_path / "bags"), "--out", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    assert "ep_unfinished: episode not finished" in out
    assert "ep_lossy: image missing for 2 of 7 steps (first: [1, 2])" in out
    assert "1 episodes written" in out
    # a rerun skips what exists (resumable, never overwrites)
    assert main(["data", "from-bags", str(tmp_path / "bags"), "--out", str(tmp_path / "ds")]) == 0
    assert "0 episodes written" in capsys.readouterr().out


def test_a_few_lost_frames_are_filled_and_listed(tmp_path):
    from lcb_ros.runtime.bag_dataset import episode_record_from_bag

    write_bag(tmp_path / "b", drop_image_at=(3,))
    rec, extra = episode_record_from_bag(tmp_path / "b", max_missing_frames=0.2)
    assert extra["frames_filled"] == [3]
    assert rec.frames[3].mean() == pytest.approx(20)  # the frame of step 2
    rec, reason = episode_record_from_bag(tmp_path / "b", max_missing_frames=0.1)
    assert rec is None and "image missing for 1 of 7" in reason


def test_bad_arguments_name_the_value(tmp_path, capsys):
    assert main(["data", "from-bags", str(tmp_path / "missing"), "--out", str(tmp_path / "ds")]) == 2
    assert "missing" in capsys.readouterr().err
    write_bag(tmp_path / "b")
    assert main(["data", "from-bags", str(tmp_path / "b"), "--out", str(tmp_path / "ds"), "--image-size", "big"]) == 2
    assert "'big'" in capsys.readouterr().err
