"""The QoS promises of the contract, over a real in-process ROS graph."""
import os
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from lcb_msgs_py import latent, qos, topics  # noqa: E402


@pytest.fixture
def graph():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(f"qos_test_{os.getpid()}", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def spin_until(ex, cond, timeout=5.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    return cond()


def test_late_subscriber_gets_only_the_newest_latent(graph):
    node, ex = graph
    pub = node.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name, qos.latent_qos())
    for seq in range(3):
        pub.publish(latent.latent_to_msg(np.full(4, seq, np.float32), seq, "abc", 0, seq))
    got = []
    node.create_subscription(topics.LATENT.msg_class(), topics.LATENT.name,
                             lambda m: got.append(latent.latent_from_msg(m).seq), qos.latent_qos())
    assert spin_until(ex, lambda: got)
    spin_until(ex, lambda: len(got) > 1, timeout=0.3)
    assert got == [2]


def test_silent_latent_publisher_triggers_deadline_missed(graph):
    node, ex = graph
    profile = qos.latent_qos(0.2)
    pub = node.create_publisher(topics.LATENT.msg_class(), "deadline_probe", profile)
    missed = []
    node.create_subscription(
        topics.LATENT.msg_class(), "deadline_probe", lambda m: None, profile,
        event_callbacks=SubscriptionEventCallbacks(deadline=lambda info: missed.append(info.total_count)))
    # Fast DDS arms the deadline at the first sample: one latent, then silence.
    pub.publish(latent.latent_to_msg(np.zeros(4, np.float32), 0, "abc", 0, 0))
    assert spin_until(ex, lambda: missed, timeout=3.0)


def test_named_profiles_and_bad_values():
    assert qos.by_name("sensor") is qos.SENSOR
    assert topics.qos_for(topics.IMAGE) is qos.SENSOR
    assert topics.qos_for(topics.LATENT, 0.0).deadline.nanoseconds == 0
    with pytest.raises(ValueError, match="'FAST'"):
        qos.by_name("FAST")
    with pytest.raises(ValueError, match="-1"):
        qos.latent_qos(-1)
