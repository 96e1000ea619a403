"""`lcb bag play`: the schedule (ROS-free) and a playback heard by subscribers with the contract's QoS."""
import argparse
import json

import pytest

import nodes_support as ns
from lcb_msgs_py import topics
from lcb_ros import bags
from lcb_ros.cli_runtime import cmd_bag_play
from lcb_ros.runtime.bag_player import make_player, plan_playback

STORE = bags.typestore()
T = STORE.types
MS = 10**6


def cdr(msgtype, msg):
    return STORE.serialize_cdr(msg, msgtype)


def clock_cdr(t_ns):
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return cdr("rosgraph_msgs/msg/Clock", T["rosgraph_msgs/msg/Clock"](clock=stamp))


def string_cdr(text):
    return cdr("std_msgs/msg/String", T["std_msgs/msg/String"](data=text))


def write_bag(path, episode, messages, carried=()):
    writer = bags.EpisodeBagWriter(path)
    for topic, msgtype, t_ns, data in messages:
        writer.write(topic, msgtype, t_ns, data)
    info = bags.EpisodeInfo(episode_id=episode, family="block_to_block", instruction=f"push {episode}", seed=episode)
    writer.close(info, {bags.CUSTOM_PREFIX + "carried_over": json.dumps(sorted(carried))})


@pytest.fixture
def two_bags(tmp_path):
    """Episode 0: an instruction carried over from 9 s before it began, then /clock and replies
    over 200 ms. Episode 1: /clock over 100 ms."""
    clock, string = "rosgraph_msgs/msg/Clock", "std_msgs/msg/String"
    write_bag(tmp_path / "ep_0000", 0, [
        ("instruction", string, 1_000 * MS, string_cdr("push the red moon")),
        ("/clock", clock, 10_000 * MS, clock_cdr(10_000 * MS)),
        ("planner/reply", string, 10_050 * MS, string_cdr("Sure, I will push it <ACT>.")),
        ("/clock", clock, 10_100 * MS, clock_cdr(10_100 * MS)),
        ("/clock", clock, 10_200 * MS, clock_cdr(10_200 * MS)),
    ], carried=("instruction",))
    write_bag(tmp_path / "ep_0001", 1, [
        ("/clock", clock, 10_300 * MS, clock_cdr(10_300 * MS)),
        ("/clock", clock, 10_400 * MS, clock_cdr(10_400 * MS)),
    ])
    return tmp_path


def test_schedule_follows_log_time_at_the_rate_bag_after_bag(two_bags):
    items = list(plan_playback(two_bags, rate=2.0).items())
    got = [(i.offset_ns // MS, i.topic) for i in items]
    # the carried instruction goes out at the start, not 9 s (4.5 s at rate 2) before the clock
    # episode 1 follows 100 ms after episode 0's last message, as recorded (50 ms at rate 2)
    assert got == [(0, "instruction"), (0, "/clock"), (25, "planner/reply"), (50, "/clock"), (100, "/clock"),
                   (150, "/clock"), (200, "/clock")]
    assert items[2].cdr == string_cdr("Sure, I will push it <ACT>.")  # the recorded bytes, unchanged


def test_a_bag_from_another_run_starts_where_the_last_ended(two_bags):
    write_bag(two_bags / "ep_0002", 0, [("/clock", "rosgraph_msgs/msg/Clock", t * MS, clock_cdr(t * MS)) for t in (500, 600)])
    offsets = [i.offset_ns // MS for i in plan_playback(two_bags).items()]
    assert offsets[-3:] == [400, 400, 500]  # its clock went back: no gap, then its own 100 ms


def test_topics_and_exclude_choose_what_is_played(two_bags):
    assert plan_playback(two_bags, topics=["planner/reply"]).topics == {"planner/reply": "std_msgs/msg/String"}
    assert set(plan_playback(two_bags, exclude=["/clock"]).topics) == {"instruction", "planner/reply"}


@pytest.mark.parametrize("kwargs, named", [
    ({"topics": ["camera/image_raw"]}, "camera/image_raw"),
    ({"exclude": ["/clok"]}, "/clok"),
    ({"rate": 0.0}, "0.0"),
    ({"rate": float("nan")}, "nan"),
])
def test_bad_requests_name_the_value(two_bags, kwargs, named):
    with pytest.raises(ValueError, match=named.replace(".", r"\.")):
        plan_playback(two_bags, **kwargs)


def test_cli_reports_a_bad_request_without_starting_ros(two_bags, capsys):
    args = argparse.Namespace(path=str(two_bags), rate=1.0, topics=["action"], exclude=None, delay=0.0,
                              wait_for=None, wait_timeout=0.5)
    assert cmd_bag_play(args) == 2
    assert "'action'" in capsys.readouterr().err
    args = argparse.Namespace(path=str(two_bags / "nope"), rate=1.0, topics=None, exclude=None, delay=0.0,
                              wait_for=None, wait_timeout=0.5)
    assert cmd_bag_play(args) == 2
    args = argparse.Namespace(path=str(two_bags), rate=1.0, topics=None, exclude=None, delay=0.0,
                              wait_for="action", wait_timeout=0.5)
    assert cmd_bag_play(args) == 2
    assert "--wait-for: no bag" in capsys.readouterr().err


def test_subscribers_with_the_contract_qos_hear_every_message_in_order(two_bags):
    graph = ns.Graph()
    try:
        player = graph.add(make_player, plan_playback(two_bags, rate=1.0))  # /clock keeps 1: 100 ms apart
        probe = graph.probe()
        heard = []
        for name in ("instruction", "planner/reply", "/clock"):
            topic = topics.BY_NAME[name]
            probe.create_subscription(topic.msg_class(), name, lambda m, n=name: heard.append((n, m)),
                                      topics.qos_for(topic))
        assert graph.spin_until(lambda: all(p.get_subscription_count() for p in player.publishers_by_topic.values()))
        graph.spin_for(0.3)   # discovery is two-sided: let the subscriptions match the writers too
        assert player.play(graph.executor.spin_once) == 7
        assert graph.spin_until(lambda: len(heard) == 7)
        assert [m.data for n, m in heard if n != "/clock"] == ["push the red moon", "Sure, I will push it <ACT>."]
        assert [(m.clock.sec, m.clock.nanosec // MS) for n, m in heard if n == "/clock"] == \
            [(10, 0), (10, 100), (10, 200), (10, 300), (10, 400)]
        assert player.counts == {"instruction": 1, "planner/reply": 1, "/clock": 5}
    finally:
        graph.close()


def action_cdr(t_ns, x):
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    msg = T["geometry_msgs/msg/Vector3Stamped"](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="board"),
                                                vector=T["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0))
    return cdr("geometry_msgs/msg/Vector3Stamped", msg)


def write_answered_bag(path, episode=0):
    """A frame's step (/clock 10.1 s), the node's action for it, and a reply the recorder logged
    1 ms after the action."""
    clock, string, vec = "rosgraph_msgs/msg/Clock", "std_msgs/msg/String", "geometry_msgs/msg/Vector3Stamped"
    write_bag(path, episode, [
        ("/clock", clock, 10_000 * MS, clock_cdr(10_000 * MS)),
        ("/clock", clock, 10_100 * MS, clock_cdr(10_100 * MS)),
        ("action", vec, 10_100 * MS, action_cdr(10_100 * MS, 9.0)),
        ("planner/reply", string, 10_101 * MS, string_cdr("Sure <ACT>.")),
    ])


@pytest.fixture
def answered_bag(tmp_path):
    write_answered_bag(tmp_path / "ep_0000")
    return tmp_path


def test_a_waited_for_topic_is_planned_but_not_published(answered_bag):
    plan = plan_playback(answered_bag, topics=["planner/reply"], wait_for="action")
    assert set(plan.topics) == {"planner/reply", "action"} and set(plan.published) == {"planner/reply"}
    assert [i.topic for i in plan.items()] == ["action", "planner/reply"]
    with pytest.raises(ValueError, match="'actoin'"):
        plan_playback(answered_bag, wait_for="actoin")
    with pytest.raises(ValueError, match="also in --exclude"):
        plan_playback(answered_bag, exclude=["action"], wait_for="action")
    with pytest.raises(ValueError, match="std_msgs/msg/String has no header"):
        make_player(plan_playback(answered_bag, wait_for="planner/reply"))


def _replay_answering_late(bag, wait_for, answer_after_s=0.3, wait_timeout_s=2.0, answer_once=False):
    """Play `bag` into a graph whose stand-in node answers each /clock tick with an action of that
    stamp `answer_after_s` late (with answer_once, each stamp only the first time); what a probe
    hears on action and planner/reply, in order."""
    import time

    graph = ns.Graph()
    try:
        plan = plan_playback(bag, exclude=None if wait_for else ["action"], wait_for=wait_for)
        player = graph.add(make_player, plan, wait_timeout_s=wait_timeout_s)
        node, probe = graph.probe("stand_in_policy"), graph.probe()
        out = node.create_publisher(topics.ACTION.msg_class(), "action", topics.qos_for(topics.ACTION))
        due, seen = [], set()

        def on_clock(m):
            stamp = (m.clock.sec, m.clock.nanosec)
            if not (answer_once and stamp in seen):
                due.append((time.monotonic() + answer_after_s, m.clock))
            seen.add(stamp)

        node.create_subscription(topics.CLOCK.msg_class(), "/clock", on_clock, topics.qos_for(topics.CLOCK))
        heard = []
        probe.create_subscription(topics.ACTION.msg_class(), "action",
                                  lambda m: heard.append(("action", m.header.stamp.nanosec // MS, m.vector.x)),
                                  topics.qos_for(topics.ACTION))
        probe.create_subscription(topics.REPLY.msg_class(), "planner/reply", lambda m: heard.append(("reply",)),
                                  topics.qos_for(topics.REPLY))

        def spin_once(timeout_sec):
            graph.executor.spin_once(timeout_sec=timeout_sec)
            while due and due[0][0] <= time.monotonic():
                msg = topics.ACTION.msg_class()()
                msg.header.stamp, msg.vector.x = due.pop(0)[1], 1.0
                out.publish(msg)

        assert graph.spin_until(lambda: all(p.get_subscription_count() for p in player.publishers_by_topic.values())
                                and out.get_subscription_count() == (2 if wait_for else 1))
        graph.spin_for(0.3)
        player.play(spin_once)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            spin_once(0.01)
        return heard, player
    finally:
        graph.close()


def test_wait_for_holds_what_was_logged_after_the_answer_until_the_live_answer(answered_bag):
    heard, player = _replay_answering_late(answered_bag, wait_for="action")
    # the live node's answer (x = 1) to the 10.1 s frame comes before the reply, as recorded; the
    # bag's own action (x = 9) is never published
    assert [h for h in heard if h[0] == "reply" or h[1] == 100] == [("action", 100, 1.0), ("reply",)]
    assert player.waits == {"answered": 1, "timed_out": 0}
    assert player.counts == {"/clock": 2, "planner/reply": 1}


def test_without_wait_for_the_reply_overtakes_a_late_answer(answered_bag):
    heard, _ = _replay_answering_late(answered_bag, wait_for=None)
    assert [h for h in heard if h[0] == "reply" or h[1] == 100] == [("reply",), ("action", 100, 1.0)]


def test_an_answer_that_never_comes_times_out_and_playback_goes_on(answered_bag):
    heard, player = _replay_answering_late(answered_bag, wait_for="action", answer_after_s=30.0, wait_timeout_s=0.2)
    assert player.waits == {"answered": 0, "timed_out": 1}
    assert ("reply",) in heard and not [h for h in heard if h[0] == "action"]


def test_an_answer_counts_only_for_its_own_bag(tmp_path):
    """Bags of two runs share sim stamps: the second run's action is waited for afresh, not taken
    as answered by the first run's answer of the same stamp."""
    write_answered_bag(tmp_path / "ep_0000", 0)
    write_answered_bag(tmp_path / "ep_0001", 1)
    _, player = _replay_answering_late(tmp_path, wait_for="action", wait_timeout_s=0.5, answer_once=True)
    assert player.waits == {"answered": 1, "timed_out": 1}
