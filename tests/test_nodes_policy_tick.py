"""The order in which the policy node reads what arrives together.

The node's timer and the camera tick at the same instants of sim time, and the executor may run
the timer before that frame's callbacks: a tick that finds nothing new must then act on the frame
as soon as it is complete (once), instead of losing that frame's action. And a new episode's
instruction and status, sent just before its first frame, must be read before that frame is
answered."""
import time

import numpy as np
import pytest

import nodes_support as ns
from lcb_msgs_py import codecs, topics
from lcb_ros.nodes.policy_node import PolicyNode


@pytest.fixture
def graph():
    g = ns.Graph()
    yield g
    g.close()


def publish_frame(pubs, stamp_ns):
    image, pose, target = pubs
    image.publish(codecs.image_to_msg(np.zeros((36, 64, 3), np.uint8), stamp_ns))
    pose.publish(codecs.pose_to_msg(np.array([0.3, 0.0]), stamp_ns))
    target.publish(codecs.pose_to_msg(np.array([0.3, 0.0]), stamp_ns))


def test_a_tick_with_no_new_frame_acts_once_on_the_next_complete_frame(graph):
    # 0.01 Hz: the node's own timer never fires during the test; the test is the timer
    node = graph.add(PolicyNode, ns.tiny_runner(), overrides=ns.params(rate_hz=0.01, **ns.SMALL_CAMERA))
    probe = graph.probe()
    actions = []
    probe.create_subscription(topics.ACTION.msg_class(), topics.ACTION.name,
                              lambda m: actions.append(codecs.stamp_to_ns(m.header.stamp)), topics.qos_for(topics.ACTION))
    pubs = [probe.create_publisher(t.msg_class(), t.name, topics.qos_for(t))
            for t in (topics.IMAGE, topics.EE_POSE, topics.EE_TARGET)]
    assert graph.spin_until(lambda: all(p.get_subscription_count() for p in pubs), timeout=5)

    node.try_act()                      # the tick comes first: nothing to answer yet
    assert node.counts["actions"] == 0
    publish_frame(pubs, 1_000_000_000)  # ... then its frame
    assert graph.spin_until(lambda: actions == [1_000_000_000], timeout=5)

    publish_frame(pubs, 1_100_000_000)  # a frame with no tick due: no action until the next tick
    graph.spin_for(0.3)
    assert node.obs.latest[0] == 1_100_000_000 and actions == [1_000_000_000]
    node.try_act()                      # the tick answers it at once
    assert graph.spin_until(lambda: actions == [1_000_000_000, 1_100_000_000], timeout=5)
    assert node.counts["actions"] == 2


def test_latent_age_counts_from_the_frame_when_the_clock_lags_it(graph):
    # The bridge sends a frame before that instant's /clock. Here no /clock ever comes (sim time
    # reads 0), so only the frame's stamp says 2 s have passed since the latent was planned.
    from lcb_msgs_py import latent

    node = graph.add(PolicyNode, ns.tiny_runner(latent_timeout=1.0), overrides=ns.params(
        rate_hz=0.01, use_sim_time=True, latent_timeout=1.0, **ns.SMALL_CAMERA))
    probe = graph.probe()
    pubs = [probe.create_publisher(t.msg_class(), t.name, topics.qos_for(t))
            for t in (topics.IMAGE, topics.EE_POSE, topics.EE_TARGET)]
    pub_latent = probe.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name, topics.qos_for(topics.LATENT))
    assert graph.spin_until(lambda: all(p.get_subscription_count() for p in pubs + [pub_latent]), timeout=5)
    pub_latent.publish(latent.latent_to_msg(np.ones(node.runner.latent_dim, np.float32), 1_000_000_000, "abc", 0, 0))
    assert graph.spin_until(lambda: node.latent is not None, timeout=5)

    publish_frame(pubs, 1_500_000_000)  # 0.5 s after planning: fresh
    assert graph.spin_until(lambda: node.obs.latest is not None and node.obs.latest[0] == 1_500_000_000, timeout=5)
    node.try_act()
    assert node.last_reason == "ok" and node.latent_age_s == pytest.approx(0.5)
    publish_frame(pubs, 3_000_000_000)  # 2 s after planning: stale, although the clock still reads 0
    assert graph.spin_until(lambda: node.obs.latest[0] == 3_000_000_000, timeout=5)
    node.try_act()
    assert node.last_reason == "stale_latent" and node.latent_age_s == pytest.approx(2.0)


def test_a_new_episodes_first_frame_is_not_answered_under_the_last_episodes_latent(graph):
    # The bridge sends a new episode's instruction and status, then its first frame. When they are
    # all waiting at once, the node must read the instruction and the status first: it holds (the
    # latent is the last episode's) with its effector history reset, instead of pushing once
    # toward the old goal (what --ros bags showed in about one episode in five).
    from lcb_msgs_py import latent, status

    node = graph.add(PolicyNode, ns.tiny_runner(), overrides=ns.params(
        rate_hz=0.01, use_sim_time=True, **ns.SMALL_CAMERA))   # no /clock: ages count from the frame
    episode_at_act = []   # the episode the node believed in at each action
    act = node.runner.act

    def act_noting_episode(*args, **kwargs):
        episode_at_act.append(node.episode)
        return act(*args, **kwargs)

    node.runner.act = act_noting_episode
    probe = graph.probe()
    actions = {}
    probe.create_subscription(topics.ACTION.msg_class(), topics.ACTION.name,
                              lambda m: actions.__setitem__(codecs.stamp_to_ns(m.header.stamp),
                                                            codecs.action_from_msg(m)), topics.qos_for(topics.ACTION))
    frame = [probe.create_publisher(t.msg_class(), t.name, topics.qos_for(t))
             for t in (topics.IMAGE, topics.EE_POSE, topics.EE_TARGET)]
    control = {t.name: probe.create_publisher(t.msg_class(), t.name, topics.qos_for(t))
               for t in (topics.LATENT, topics.INSTRUCTION, topics.TASK_STATUS)}
    assert graph.spin_until(lambda: all(p.get_subscription_count() for p in frame + list(control.values())), timeout=5)

    def start(episode, text, stamp_ns):
        control["instruction"].publish(topics.INSTRUCTION.msg_class()(data=text))
        st = status.TaskStatus(episode=episode, family="block_to_block", seed=episode, instruction=text,
                               low_level_instruction=text, stage="start", step=0, success=False,
                               done=False, clip_count=0)
        control["task/status"].publish(status.status_to_msg(st, stamp_ns))
        publish_frame(frame, stamp_ns)

    first = "push the red star to the blue cube"
    control["planner/act_latent"].publish(latent.latent_to_msg(
        np.ones(node.runner.latent_dim, np.float32), 500_000_000, latent.instruction_id(first), 0, 0))
    start(0, first, 1_000_000_000)
    node.try_act()   # the tick is due before anything has arrived
    assert graph.spin_until(lambda: 1_000_000_000 in actions, timeout=5)
    assert node.last_reason == "ok" and np.any(actions[1_000_000_000] != 0)

    node.try_act()   # nothing new: the tick stays due for the next complete frame
    start(1, "slide the green moon to the top left corner", 2_000_000_000)
    time.sleep(0.3)  # everything waits at once, as when the node is busy acting
    assert graph.spin_until(lambda: 2_000_000_000 in actions, timeout=5)
    assert node.last_reason == "other_instruction"
    assert np.all(actions[2_000_000_000] == 0)
    assert episode_at_act == [0, 1]
