"""`lcb topic pub`: YAML -> message fields, the contract's types, and a message reaching a subscriber.
`lcb topic info`: endpoints with their QoS, and the pairs that cannot connect."""
import os
import subprocess
import sys

import pytest

rclpy = pytest.importorskip("rclpy")

from lcb_msgs_py import qos, topics  # noqa: E402
from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env  # noqa: E402
from lcb_ros.runtime.topic_info import incompatible_pairs, qos_summary  # noqa: E402
from lcb_ros.runtime.topic_pub import fill_message, resolve_type  # noqa: E402

ENV = private_graph_env(pick_domain_id(seed=os.getpid() + 57))


def test_nested_fields_and_sequences_of_messages_are_filled():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    pose = fill_message(PoseStamped(), {"header": {"stamp": {"sec": 3}, "frame_id": "board"},
                                        "pose": {"position": {"x": 1, "y": 0.25}}})
    assert (pose.header.stamp.sec, pose.header.frame_id) == (3, "board")
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.orientation.w) == (1.0, 0.25, 1.0)
    status = fill_message(DiagnosticArray(), {"status": [{"name": "task", "values": [{"key": "step", "value": "4"}]}]})
    assert status.status[0].name == "task" and status.status[0].values[0].value == "4"
    from std_msgs.msg import Float32MultiArray

    array = fill_message(Float32MultiArray(), {"data": [1, 0.5]})
    assert list(array.data) == [1.0, 0.5]
    with pytest.raises(ValueError, match=r"data\[1\] is a float field, got 'x'"):
        fill_message(Float32MultiArray(), {"data": [1, "x"]})


@pytest.mark.parametrize("values, named", [
    ({"dat": "x"}, "'dat'"),                      # no such field: the valid ones are listed
    ({"data": 3}, "data"),                        # wrong type for a string
    ("separate 3", "'separate 3'"),               # not a mapping
])
def test_a_bad_field_is_named(values, named):
    from std_msgs.msg import String

    with pytest.raises(ValueError, match=named):
        fill_message(String(), values)


def test_the_contract_gives_type_and_qos():
    name, type_name, profile = resolve_type("/task/start", None)
    assert (name, type_name, profile) == ("task/start", "std_msgs/msg/String", qos.COMMAND)
    with pytest.raises(ValueError, match="geometry_msgs/msg/Twist"):
        resolve_type("instruction", "geometry_msgs/msg/Twist")
    with pytest.raises(ValueError, match="'cmd_vel'.*--type"):
        resolve_type("cmd_vel", None)


def lcb(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "lcb_ros.cli", *args], env={**os.environ, **ENV},
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def graph():
    """A private ROS context on this test's domain, and an executor to spin it while a CLI runs."""
    from rclpy.executors import SingleThreadedExecutor

    saved = {k: os.environ.get(k) for k in ENV}
    os.environ.update(ENV)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    node = rclpy.create_node("planner", context=ctx)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    for k, v in saved.items():
        os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def spin_while(executor, proc):
    while proc.poll() is None:
        executor.spin_once(timeout_sec=0.05)
    executor.spin_once(timeout_sec=0.5)  # what the last publish delivered


def test_pub_reaches_a_subscriber(graph):
    node, executor = graph
    heard = []
    node.create_subscription(topics.TASK_START.msg_class(), topics.TASK_START.name,
                             lambda m: heard.append(m.data), topics.qos_for(topics.TASK_START))
    proc = subprocess.Popen([sys.executable, "-m", "lcb_ros.cli", "topic", "pub", "task/start",
                             "{data: separate 3}", "--times", "2", "--rate", "5", "--wait", "30"],
                            env={**os.environ, **ENV}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    spin_while(executor, proc)
    assert proc.communicate(timeout=30) and proc.returncode == 0
    assert heard == ["separate 3", "separate 3"]


def test_pub_says_when_no_one_listens_or_a_field_is_wrong():
    lonely = lcb("topic", "pub", "task/start", "{data: separate 3}", "--wait", "1")
    assert lonely.returncode == 2 and "no subscriber on '/task/start' after 1 s" in lonely.stdout + lonely.stderr
    bad = lcb("topic", "pub", "task/start", "{dat: x}")
    assert bad.returncode == 2 and "'dat'" in bad.stderr


def endpoint(node, profile, namespace="/"):
    from types import SimpleNamespace

    return SimpleNamespace(node_name=node, node_namespace=namespace, qos_profile=profile)


def test_info_names_the_pairs_whose_qos_cannot_connect():
    assert qos_summary(qos.latent_qos()) == "reliable, transient_local, keep_last 1, deadline 10 s"
    assert qos_summary(qos.SENSOR) == "best_effort, volatile, keep_last 5"
    pubs = [endpoint("planner", qos.latent_qos()), endpoint("camera", qos.SENSOR, "/robot1")]
    subs = [endpoint("policy", qos.latent_qos()), endpoint("impatient", qos.latent_qos(2.0)),
            endpoint("strict", qos.STATE)]
    bad = {(p, s): why for p, s, why in incompatible_pairs(pubs, subs)}
    assert set(bad) == {("/planner", "/impatient"), ("/robot1/camera", "/policy"), ("/robot1/camera", "/impatient"),
                        ("/robot1/camera", "/strict")}
    assert "deadline" in bad[("/planner", "/impatient")]
    assert "reliab" in bad[("/robot1/camera", "/strict")].lower()


def test_info_lists_live_endpoints(graph):
    node, executor = graph
    node.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name, topics.qos_for(topics.LATENT))
    node.create_subscription(topics.LATENT.msg_class(), topics.LATENT.name, lambda m: None, qos.latent_qos(2.0))
    proc = subprocess.Popen([sys.executable, "-m", "lcb_ros.cli", "topic", "info", "planner/act_latent",
                             "--wait", "6"], env={**os.environ, **ENV}, stdout=subprocess.PIPE, text=True)
    spin_while(executor, proc)
    out = proc.communicate(timeout=30)[0]
    assert proc.returncode == 0
    assert "Type: std_msgs/msg/Float32MultiArray\nPublishers: 1\n  /planner  reliable, transient_local, " \
           "deadline 10 s\nSubscriptions: 1" in out
    assert "Incompatible QoS: 1 pair(s)\n  /planner -> /planner: ERROR: Subscription deadline" in out
