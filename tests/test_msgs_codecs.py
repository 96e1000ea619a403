"""Round trips and rejections of the topic-contract codecs (no ROS graph needed)."""
import math

import numpy as np
import pytest

from lcb_msgs_py import codecs, latent, status, topics


def test_image_round_trip_and_size_checks():
    rgb = np.random.default_rng(0).integers(0, 255, (180, 320, 3), dtype=np.uint8)
    msg = codecs.image_to_msg(rgb, 1_500_000_000)
    assert (msg.width, msg.height, msg.encoding, msg.step) == (320, 180, "rgb8", 960)
    assert codecs.stamp_to_ns(msg.header.stamp) == 1_500_000_000
    np.testing.assert_array_equal(codecs.image_from_msg(msg, expected_hw=(180, 320)), rgb)
    with pytest.raises(codecs.MalformedMessage, match="expected 160x90, got 320x180") as e:
        codecs.image_from_msg(msg, expected_hw=(90, 160))
    assert e.value.kind == "image_size"
    msg.encoding = "bgr8"
    with pytest.raises(codecs.MalformedMessage, match="'bgr8'") as e:
        codecs.image_from_msg(msg)
    assert e.value.kind == "image_encoding"
    msg.encoding = "rgb8"
    msg.data = rgb.tobytes()[:-3]
    with pytest.raises(codecs.MalformedMessage) as e:
        codecs.image_from_msg(msg)
    assert e.value.kind == "image_size"
    with pytest.raises(ValueError, match="float32"):
        codecs.image_to_msg(rgb.astype(np.float32), 0)


def test_camera_info_intrinsics_match_the_field_of_view():
    msg = codecs.camera_info_msg(320, 180, 38.6, 0)
    f = msg.k[4]
    assert math.degrees(2 * math.atan(90 / f)) == pytest.approx(38.6)
    assert msg.k[2] == pytest.approx(159.5)
    with pytest.raises(ValueError, match="200"):
        codecs.camera_info_msg(320, 180, 200.0, 0)


def test_pose_and_action_codecs_reject_non_finite_values():
    xy = np.array([0.4, -0.1], np.float32)
    np.testing.assert_allclose(codecs.pose_from_msg(codecs.pose_to_msg(xy, 7)), xy)
    msg = codecs.action_to_msg([0.02, -0.01], 100)
    assert codecs.stamp_to_ns(msg.header.stamp) == 100
    np.testing.assert_allclose(codecs.action_from_msg(msg), [0.02, -0.01], rtol=1e-6)
    with pytest.raises(ValueError, match="nan"):
        codecs.action_to_msg([float("nan"), 0.0], 0)
    with pytest.raises(ValueError, match="2 values"):
        codecs.action_to_msg([0.1, 0.2, 0.3], 0)
    msg.vector.y = float("inf")
    with pytest.raises(codecs.MalformedMessage) as e:
        codecs.action_from_msg(msg)
    assert e.value.kind == "action_not_finite"
    pose = codecs.pose_to_msg(xy, 0)
    pose.pose.position.x = float("nan")
    with pytest.raises(codecs.MalformedMessage):
        codecs.pose_from_msg(pose)


def test_latent_carries_stamp_instruction_episode_and_seq():
    z = np.linspace(-1, 1, 16, dtype=np.float32)
    iid = latent.instruction_id("push the red moon to the blue cube ")
    assert iid == latent.instruction_id("push the red moon to the blue cube") and len(iid) == 12
    msg = latent.latent_to_msg(z, 12_300_000_000, iid, episode=4, seq=17)
    assert [d.label for d in msg.layout.dim] == [
        "z_act", "stamp_ns=12300000000", f"instruction={iid}", "episode=4", "seq=17"]
    out = latent.latent_from_msg(msg, expected_dim=16)
    np.testing.assert_array_equal(out.z, z)
    assert (out.stamp_ns, out.instruction_id, out.episode, out.seq) == (12_300_000_000, iid, 4, 17)


def test_goal_reached_names_the_observation_and_the_latent_and_rejects_other_labels():
    msg = latent.goal_reached_to_msg(4_500_000_000, 17)
    assert msg.frame_id == "latent_seq=17" and latent.goal_reached_from_msg(msg) == (4_500_000_000, 17)
    for bad in ("seq=17", "latent_seq=", "latent_seq=-1", "latent_seq=x", ""):
        msg.frame_id = bad
        with pytest.raises(codecs.MalformedMessage, match="goal_reached_label"):
            latent.goal_reached_from_msg(msg)
    with pytest.raises(ValueError, match="-2"):
        latent.goal_reached_to_msg(0, -2)


def test_latent_accepts_torch_tensors():
    torch = pytest.importorskip("torch")
    msg = latent.latent_to_msg(torch.ones(8), 0, "abc", 0, 0)
    assert latent.latent_from_msg(msg).z.shape == (8,)


@pytest.mark.parametrize("mutate, kind", [
    (lambda m: setattr(m, "data", [0.0] * 15), "latent_size"),
    (lambda m: m.data.__setitem__(3, float("nan")), "latent_not_finite"),
    (lambda m: m.data.__setitem__(0, float("inf")), "latent_not_finite"),
    (lambda m: setattr(m.layout.dim[0], "label", "x"), "latent_layout"),
    (lambda m: setattr(m.layout, "dim", m.layout.dim[:2]), "latent_layout"),
    (lambda m: setattr(m.layout.dim[1], "label", "stamp_ns=soon"), "latent_layout"),
])
def test_latent_decoder_names_each_defect(mutate, kind):
    msg = latent.latent_to_msg(np.zeros(16, np.float32), 5, "abc", 0, 0)
    mutate(msg)
    with pytest.raises(codecs.MalformedMessage) as e:
        latent.latent_from_msg(msg, expected_dim=16)
    assert e.value.kind == kind


def test_latent_of_the_wrong_dimension_is_rejected():
    msg = latent.latent_to_msg(np.zeros(32, np.float32), 5, "abc", 0, 0)
    with pytest.raises(codecs.MalformedMessage, match="expected 16 values, got 32"):
        latent.latent_from_msg(msg, expected_dim=16)
    with pytest.raises(ValueError, match="finite"):
        latent.latent_to_msg(np.full(4, np.inf), 0, "abc", 0, 0)


def test_task_status_round_trip_and_rejections():
    st = status.TaskStatus(episode=2, family="separate", seed=9, instruction="separate the red moon",
                           low_level_instruction="separate the red moon", stage="regular", step=40,
                           success=False, done=False, clip_count=1)
    back, stamp = status.status_from_msg(status.status_to_msg(st, 4_000_000_000))
    assert back == st and stamp == 4_000_000_000
    msg = status.status_to_msg(st, 0)
    msg.status[0].values[6].value = "forty"  # step
    with pytest.raises(codecs.MalformedMessage, match="forty"):
        status.status_from_msg(msg)
    msg.status = []
    with pytest.raises(codecs.MalformedMessage) as e:
        status.status_from_msg(msg)
    assert e.value.kind == "task_status"


def test_task_start_parsing():
    fams = ("block_to_block", "separate")
    assert status.parse_task_start("separate 3", fams) == ("separate", 3)
    assert status.parse_task_start("block_to_block", fams) == ("block_to_block", None)
    for bad in ("", "fly 3", "separate three", "separate 1 2", "separate -1"):
        with pytest.raises(codecs.MalformedMessage, match="task_start"):
            status.parse_task_start(bad, fams)


def test_topic_table_is_relative_except_clock_and_diagnostics():
    absolute = {t.name for t in topics.ALL if t.name.startswith("/")}
    assert absolute == {"/clock", "/diagnostics"}
    assert topics.LATENT.msg_class().__name__ == "Float32MultiArray"
    assert topics.DIAGNOSTICS not in topics.RECORDED and topics.LATENT in topics.RECORDED
