"""Every subscription of every node: a malformed message is counted and dropped, the node lives.

Each case publishes one bad message, waits for the node's drop counter for that topic and kind
to rise, then checks the node still does its job with a good message afterwards.
"""
import itertools
import time

import numpy as np
import pytest

import nodes_support as ns
from lcb_msgs_py import codecs, latent, status, topics
from lcb_ros.nodes.planner_node import PlannerNode
from lcb_ros.nodes.policy_node import PolicyNode
from sim_bridge.node import SimBridgeNode


@pytest.fixture(scope="module")
def planner(tmp_path_factory):
    return ns.tiny_planner(tmp_path_factory.mktemp("tiny_llm"))


@pytest.fixture
def graph():
    g = ns.Graph()
    yield g
    g.close()


def publisher(probe, topic):
    return probe.create_publisher(topic.msg_class(), topic.name, topics.qos_for(topic))


def good_status(step=0, episode=0):
    st = status.TaskStatus(episode=episode, family="block_to_block", seed=0, instruction="push the moon",
                           low_level_instruction="push the moon", stage="start", step=step,
                           success=False, done=False, clip_count=0)
    return status.status_to_msg(st, 1_000_000_000 + step)


def bad_image(encoding="rgb8", w=64, h=36):
    msg = codecs.image_to_msg(np.zeros((h, w, 3), np.uint8), 5)
    msg.encoding = encoding
    return msg


def nan_pose():
    msg = codecs.pose_to_msg([0.4, 0.0], 5)
    msg.pose.position.y = float("nan")
    return msg


def bad_latent(kind):
    msg = latent.latent_to_msg(np.zeros(16 if kind != "size" else 9, np.float32), 5, "abc", 0, 0)
    if kind == "nan":
        msg.data[2] = float("nan")
    if kind == "layout":
        msg.layout.dim = msg.layout.dim[:1]
    return msg


def bad_status():
    msg = good_status()
    msg.status[0].values = msg.status[0].values[:3]
    return msg


def inf_action():
    msg = codecs.action_to_msg([0.0, 0.0], 5)
    msg.vector.x = float("inf")
    return msg


POLICY_CASES = [
    (topics.IMAGE, lambda: bad_image("bgr8"), "image_encoding"),
    (topics.IMAGE, lambda: bad_image(w=320, h=180), "image_size"),
    (topics.EE_POSE, nan_pose, "pose_not_finite"),
    (topics.EE_TARGET, nan_pose, "pose_not_finite"),
    (topics.LATENT, lambda: bad_latent("size"), "latent_size"),
    (topics.LATENT, lambda: bad_latent("nan"), "latent_not_finite"),
    (topics.LATENT, lambda: bad_latent("layout"), "latent_layout"),
    (topics.INSTRUCTION, lambda: topics.INSTRUCTION.msg_class()(data="  "), "empty_instruction"),
    (topics.TASK_STATUS, bad_status, "task_status"),
]


@pytest.mark.parametrize("topic, make_bad, kind", POLICY_CASES, ids=[f"{t.name}:{k}" for t, _, k in POLICY_CASES])
def test_policy_node_drops_malformed(graph, topic, make_bad, kind):
    node = graph.add(PolicyNode, ns.tiny_runner(), overrides=ns.params(**ns.SMALL_CAMERA))
    pub = publisher(graph.probe(), topic)
    key = f"{topic.name}:{kind}"
    assert graph.spin_until(lambda: pub.publish(make_bad()) or node.drops.counts[key] > 0, timeout=5)
    # still alive: a good latent is taken
    good = publisher(graph.probe("probe2"), topics.LATENT)
    good.publish(latent.latent_to_msg(np.ones(16, np.float32), 7, "abc", 0, 3))
    assert graph.spin_until(lambda: node.latent is not None and node.latent.seq == 3)


PLANNER_CASES = [
    (topics.IMAGE, lambda: bad_image("mono8"), "image_encoding"),
    (topics.IMAGE, lambda: bad_image(w=32, h=18), "image_size"),
    (topics.INSTRUCTION, lambda: topics.INSTRUCTION.msg_class()(data=""), "empty_instruction"),
    (topics.TASK_STATUS, bad_status, "task_status"),
]


@pytest.mark.parametrize("topic, make_bad, kind", PLANNER_CASES, ids=[f"{t.name}:{k}" for t, _, k in PLANNER_CASES])
def test_planner_node_drops_malformed(graph, planner, topic, make_bad, kind):
    node = graph.add(PlannerNode, planner, overrides=ns.params(**ns.SMALL_CAMERA))
    probe = graph.probe()
    pub = publisher(probe, topic)
    key = f"{topic.name}:{kind}"
    assert graph.spin_until(lambda: pub.publish(make_bad()) or node.drops.counts[key] > 0, timeout=5)
    # still alive: a good instruction + image + status produce a latent
    got = []
    probe.create_subscription(topics.LATENT.msg_class(), topics.LATENT.name, got.append,
                              topics.qos_for(topics.LATENT))
    publisher(probe, topics.INSTRUCTION).publish(topics.INSTRUCTION.msg_class()(data="push the moon"))
    img, st = publisher(probe, topics.IMAGE), publisher(probe, topics.TASK_STATUS)
    tick, last = itertools.count(), [0.0]

    def feed():
        # As a running sim does: stamps move on (a plan asked for "the frame after now" is served),
        # at a camera's rate (a flood of frames would keep the worker from the node's lock).
        if time.monotonic() - last[0] >= 0.02:
            last[0], k = time.monotonic(), next(tick)
            img.publish(codecs.image_to_msg(np.zeros((36, 64, 3), np.uint8), 1_000_000_000 + k * 100_000_000))
            st.publish(good_status(step=k))
        return bool(got)

    assert graph.spin_until(feed, timeout=20)


SIM_CASES = [
    (topics.ACTION, inf_action, "action_not_finite"),
    (topics.TASK_START, lambda: topics.TASK_START.msg_class()(data="juggle 3"), "task_start"),
    (topics.TASK_START, lambda: topics.TASK_START.msg_class()(data="separate three"), "task_start"),
]


@pytest.mark.parametrize("topic, make_bad, kind", SIM_CASES, ids=[f"{t.name}:{k}" for t, _, k in SIM_CASES])
def test_sim_bridge_drops_malformed(graph, topic, make_bad, kind):
    node = graph.add(SimBridgeNode, overrides=ns.params(num_blocks=4, real_time_factor=5.0, **ns.SMALL_CAMERA))
    pub = publisher(graph.probe(), topic)
    key = f"{topic.name}:{kind}"
    assert graph.spin_until(lambda: pub.publish(make_bad()) or node.drops.counts[key] > 0, timeout=5)
    steps = node.counts["steps"]
    assert graph.spin_until(lambda: node.counts["steps"] > steps + 2)  # still stepping
    assert node.episode == 0  # the bad start request did not reset anything
