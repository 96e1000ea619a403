"""`lcb topic list | echo | hz`, `lcb bag info`, `lcb run` for people without ros2cli."""
import os
import subprocess
import sys
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")

from lcb_msgs_py import codecs, qos, topics  # noqa: E402
from lcb_ros.runtime import topic_tools  # noqa: E402
from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env  # noqa: E402

ENV = private_graph_env(pick_domain_id(seed=os.getpid() + 41))


def lcb(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "lcb_ros.cli", *args], env={**os.environ, **ENV},
                          capture_output=True, text=True, timeout=timeout)


def test_messages_print_as_yaml_with_long_arrays_shortened():
    msg = codecs.action_to_msg([0.5, -0.25], 3 * 10**9 + 7)
    text = topic_tools.to_yaml(topic_tools.to_plain(msg))
    assert "header:\n  stamp:\n    sec: 3\n    nanosec: 7\n  frame_id: board" in text
    assert "vector:\n  x: 0.5\n  y: -0.25\n  z: 0.0" in text
    import numpy as np

    img = codecs.image_to_msg(np.zeros((4, 8, 3), np.uint8), 0)
    short = topic_tools.to_plain(img)["data"]
    assert len(short) == 17 and short[-1] == "... (96 items)"
    assert len(topic_tools.to_plain(img, full=True)["data"]) == 96


def test_qos_adapts_to_publishers_and_types_resolve():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    latched = topic_tools.adapted_qos([qos.LATCHED])
    assert latched.reliability == ReliabilityPolicy.RELIABLE and latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    mixed = topic_tools.adapted_qos([qos.LATCHED, qos.SENSOR])
    assert mixed.reliability == ReliabilityPolicy.BEST_EFFORT and mixed.durability == DurabilityPolicy.VOLATILE
    assert topic_tools.message_class("std_msgs/msg/String").__name__ == "String"
    with pytest.raises(ValueError, match="'nope_msgs/msg/X'"):
        topic_tools.message_class("nope_msgs/msg/X")
    stats = topic_tools.rate_stats([0, 100_000_000, 200_000_000, 300_000_000])
    assert stats["rate_hz"] == pytest.approx(10.0) and stats["window"] == 4
    assert topic_tools.rate_stats([5]) is None


@pytest.fixture(scope="module")
def publisher():
    """A latched instruction and a ~20 Hz action stream on a private domain."""
    os.environ.update(ENV)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("cli_test_pub", context=ctx)
    latched = node.create_publisher(topics.INSTRUCTION.msg_class(), topics.INSTRUCTION.name, qos.LATCHED)
    latched.publish(topics.INSTRUCTION.msg_class()(data="push the red moon"))
    actions = node.create_publisher(topics.ACTION.msg_class(), topics.ACTION.name, qos.STATE)
    stop = threading.Event()

    def stream():
        i = 0
        while not stop.is_set():
            actions.publish(codecs.action_to_msg([0.01, 0.0], 10**9 + i))
            i += 1
            time.sleep(0.05)

    thread = threading.Thread(target=stream, daemon=True)
    thread.start()
    yield
    stop.set()
    thread.join()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def test_topic_list_echo_hz_against_a_live_graph(publisher):
    listed = lcb("topic", "list", "--wait", "8")  # discovery is slow on a loaded host
    assert listed.returncode == 0
    assert "/instruction [std_msgs/msg/String]" in listed.stdout
    assert "/action [geometry_msgs/msg/Vector3Stamped]" in listed.stdout
    echo = lcb("topic", "echo", "instruction", "--count", "1")  # latched: a late subscriber gets it
    assert echo.returncode == 0 and "data: push the red moon\n---" in echo.stdout
    hz = lcb("topic", "hz", "action", "--duration", "4")
    assert hz.returncode == 0
    rates = [float(line.split()[-1]) for line in hz.stdout.splitlines() if line.startswith("average rate:")]
    assert rates and 5.0 < rates[-1] < 40.0, hz.stdout  # ~20 Hz published; the window mean is loose under load
    missing = lcb("topic", "echo", "no_such_topic", "--count", "1", timeout=60)
    assert missing.returncode == 2 and "no publisher on topic '/no_such_topic'" in missing.stdout


def test_bag_info_prints_episode_and_counts(tmp_path):
    from lcb_ros.bags import EpisodeBagWriter, EpisodeInfo
    from rclpy.serialization import serialize_message

    bag = EpisodeBagWriter(tmp_path / "ep")
    for i in range(3):
        bag.write("action", "geometry_msgs/msg/Vector3Stamped", i, serialize_message(codecs.action_to_msg([0, 0], i)))
    bag.close(EpisodeInfo(episode_id=4, family="separate", instruction="pull the red moon apart", seed=11,
                          success=True, steps=3, done=True))
    out = lcb("bag", "info", str(tmp_path))
    assert out.returncode == 0
    assert "episode 4: family=separate seed=11 steps=3 success=True done=True" in out.stdout
    assert "instruction: pull the red moon apart" in out.stdout
    assert "action       3  geometry_msgs/msg/Vector3Stamped" in out.stdout
    bad = lcb("bag", "info", str(tmp_path / "missing"))
    assert bad.returncode == 2 and "missing" in bad.stderr


def test_run_rejects_a_bad_parameter_naming_it(tmp_path):
    out = lcb("run", "recorder_node", "--ros-args", "-p", f"out_dir:={tmp_path}", "-p", "reorder_window_s:=-1.0")
    assert out.returncode == 2 and "-1.0" in out.stderr
