"""Episode bags without ROS: messages built with the rosbags Jazzy typestore, split per episode,
episode facts in metadata, read back with rosbags and with the independent mcap reader."""
import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

from lcb_ros import bags
from lcb_ros.runtime.episode_recorder import EpisodeRecorder

STORE = bags.typestore()
T = STORE.types
LATCHED_QOS = [Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                   QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)]


def stamp(t_ns):
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def string_cdr(text):
    return STORE.serialize_cdr(T["std_msgs/msg/String"](data=text), "std_msgs/msg/String")


def action_cdr(t_ns, dx):
    header = T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id="board")
    msg = T["geometry_msgs/msg/Vector3Stamped"](
        header=header, vector=T["geometry_msgs/msg/Vector3"](x=dx, y=0.0, z=0.0))
    return STORE.serialize_cdr(msg, "geometry_msgs/msg/Vector3Stamped")


def info(ep, steps=0, success=False, done=False):
    return bags.EpisodeInfo(episode_id=ep, family="block_to_block", instruction=f"push {ep}",
                            seed=100 + ep, success=success, steps=steps, done=done)


def record_two_episodes(out_dir):
    """Two episodes; each episode's first action arrives *before* its status, and episode 0's last
    action after episode 1's status (DDS orders per topic only): routing by stamp sorts it out."""
    rec = EpisodeRecorder(out_dir, latched_topics=("instruction",), reorder_window_s=1.0)
    wall = iter(range(1000))
    act = "geometry_msgs/msg/Vector3Stamped"
    # before any episode: dropped, but the latched instruction is remembered
    rec.on_message("action", act, 1, 1, action_cdr(1, 0.5), wall_s=next(wall) * 0.1)
    rec.on_message("instruction", "std_msgs/msg/String", 2, 2, string_cdr("push 0"), LATCHED_QOS, next(wall) * 0.1)
    late = None
    for ep, n in ((0, 5), (1, 3)):
        for step in range(n):
            t = (ep * 100 + step + 10) * 10**6
            cdr = action_cdr(t, 0.01 * step)
            if ep == 0 and step == n - 1:
                late = (t, cdr)  # delivered after episode 1 started
            else:
                rec.on_message("action", act, t, bags.header_stamp_ns(cdr), cdr, wall_s=next(wall) * 0.1)
            rec.on_status(info(ep, steps=step, success=step == n - 1, done=step == n - 1), t, next(wall) * 0.1)
            if ep == 1 and step == 0:
                rec.on_message("action", act, late[0] + 5, bags.header_stamp_ns(late[1]), late[1],
                               wall_s=next(wall) * 0.1)
    rec.close()
    return rec, rec.stats.closed_paths


def test_header_stamp_is_read_from_cdr_bytes():
    assert bags.header_stamp_ns(action_cdr(12 * 10**9 + 345, 0.0)) == 12 * 10**9 + 345
    clock = STORE.serialize_cdr(T["rosgraph_msgs/msg/Clock"](clock=stamp(7)), "rosgraph_msgs/msg/Clock")
    assert bags.header_stamp_ns(clock) == 7
    assert bags.header_stamp_ns(b"\x00\x01") is None


def test_one_bag_per_episode_with_metadata(tmp_path):
    rec, paths = record_two_episodes(tmp_path)
    assert rec.stats.bags_closed == 2
    assert rec.stats.dropped_outside_episode == 2
    assert [p.name for p in bags.find_bags(tmp_path)] == [
        "ep_0000_block_to_block_seed100", "ep_0001_block_to_block_seed101"]
    first = bags.read_bag_info(paths[0])
    assert first.episode == info(0, steps=4, success=True, done=True)
    assert first.topics["action"] == {"type": "geometry_msgs/msg/Vector3Stamped", "count": 5}
    # the latched instruction seen before the episode is carried into both bags
    assert first.topics["instruction"]["count"] == 1 and first.carried_over == ["instruction"]
    second = bags.read_bag_info(paths[1])
    assert second.episode.steps == 2 and second.topics["action"]["count"] == 3
    meta = (tmp_path / "ep_0001_block_to_block_seed101" / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and "version: 9" in meta


def test_a_latched_message_that_arrives_after_its_episode_opened_is_still_carried(tmp_path):
    """The instruction routes by receive time on the recorder's sim clock, which can lag the
    bridge's: it may route before the episode's start yet arrive after the status that opened it."""
    rec = EpisodeRecorder(tmp_path, latched_topics=("instruction",), reorder_window_s=0.0)
    rec.on_status(info(0), 50 * 10**6, wall_s=0.0)
    rec.on_message("instruction", "std_msgs/msg/String", 40 * 10**6, None, string_cdr("push 0"), LATCHED_QOS, 0.1)
    rec.on_status(info(1), 150 * 10**6, wall_s=0.2)
    rec.on_message("instruction", "std_msgs/msg/String", 140 * 10**6, None, string_cdr("push 1"), LATCHED_QOS, 0.3)
    rec.close()

    def instructions(path):
        return [m.data for _, _, _, m in bags.iter_messages(path, topics=["instruction"])]

    first, second = rec.stats.closed_paths
    # episode 0 carries its own instruction; "push 1" routes before episode 1's start, so it is
    # episode 0's last message too, and episode 1 carries it as its newest instruction
    assert instructions(first) == ["push 0", "push 1"] and bags.read_bag_info(first).carried_over == ["instruction"]
    assert instructions(second)[-1] == "push 1" and bags.read_bag_info(second).carried_over == ["instruction"]


def test_messages_round_trip_with_rosbags_and_mcap(tmp_path):
    _, paths = record_two_episodes(tmp_path)
    msgs = [m for m in bags.iter_messages(paths[0], topics=["action"])]
    xs = np.array([m.vector.x for _, _, _, m in msgs])
    np.testing.assert_allclose(xs, 0.01 * np.arange(5))
    assert [t for _, _, t, _ in msgs] == sorted(t for _, _, t, _ in msgs)

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    mcap_files = list(Path(paths[0]).glob("*.mcap"))
    assert len(mcap_files) == 1
    with open(mcap_files[0], "rb") as f:
        decoded = [(ch.topic, m.vector.x if ch.topic == "action" else m.data)
                   for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert [x for topic, x in decoded if topic == "action"] == pytest.approx(list(xs))
    assert ("instruction", "push 0") in decoded


def test_restarted_bridge_never_overwrites_a_bag(tmp_path):
    for _ in range(2):
        rec = EpisodeRecorder(tmp_path)
        rec.on_status(info(0), 5, 0.0)
        rec.on_message("instruction", "std_msgs/msg/String", 5, None, string_cdr("x"))
        rec.close()
    names = sorted(p.name for p in bags.find_bags(tmp_path))
    assert names == ["ep_0000_block_to_block_seed100", "ep_0000_block_to_block_seed100_1"]


def test_custom_data_round_trip_and_validation():
    i = info(3, steps=7, success=True)
    assert bags.EpisodeInfo.from_custom_data(i.to_custom_data()) == i
    assert json.loads(i.to_custom_data()["lcb.success"]) is True
    assert bags.EpisodeInfo.from_custom_data({"other": "1"}) is None
    with pytest.raises(ValueError, match="'7'"):
        bags.EpisodeInfo(episode_id=0, family="f", instruction="", seed="7")
    with pytest.raises(ValueError, match="-1"):
        bags.EpisodeInfo(episode_id=-1, family="f", instruction="", seed=0)


def test_unknown_type_and_missing_bag_are_clear_errors(tmp_path):
    writer = bags.EpisodeBagWriter(tmp_path / "b")
    with pytest.raises(ValueError, match="my_pkg/msg/Thing"):
        writer.add_topic("x", "my_pkg/msg/Thing")
    writer.close()
    with pytest.raises(ValueError, match="nope"):
        bags.find_bags(tmp_path / "nope")
    (tmp_path / "half").mkdir()
    with pytest.raises(ValueError, match="half"):
        bags.read_bag_info(tmp_path / "half")


def test_demo_report_counts_the_policy_goal_events_of_each_episode_bag(tmp_path):
    from lcb_ros.runtime.demo_report import bag_measurements

    rec = EpisodeRecorder(tmp_path, reorder_window_s=0.0)
    act, hdr = "geometry_msgs/msg/Vector3Stamped", "std_msgs/msg/Header"
    for step in range(6):
        t = (step + 10) * 10**6
        cdr = action_cdr(t, 0.01)
        rec.on_status(info(0, steps=step, done=step == 5), t, step * 0.1)
        rec.on_message("action", act, t, bags.header_stamp_ns(cdr), cdr, wall_s=step * 0.1)
        if step in (2, 4):   # the policy's goal head arrived twice
            goal = STORE.serialize_cdr(T[hdr](stamp=stamp(t), frame_id=f"latent_seq={step}"), hdr)
            rec.on_message("policy/goal_reached", hdr, t, t, goal, wall_s=step * 0.1)
    rec.close()
    (path,) = rec.stats.closed_paths
    measured = bag_measurements(path)
    assert measured["goal_events"] == 2 and measured["actions"] == 6
