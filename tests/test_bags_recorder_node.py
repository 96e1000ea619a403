"""recorder_node as a separate process: every published message lands in its episode's bag,
a malformed status is counted (node alive), its report says when it hears the status topic, and
SIGTERM / SIGINT close the bag properly."""
import os
import signal
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from lcb_msgs_py import codecs, latent, qos, status, topics  # noqa: E402
from lcb_ros import bags  # noqa: E402
from lcb_ros.runtime.processes import NodeSpec, ProcessGroup, node_command  # noqa: E402
from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env  # noqa: E402

ENV = private_graph_env(pick_domain_id(seed=os.getpid() + 7))


@pytest.fixture(scope="module")
def ros():
    os.environ.update(ENV)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bag_test_publisher", context=ctx)
    yield ctx, node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def spin_until(ctx, node, predicate, timeout=20.0):
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if predicate():
                return True
            executor.spin_once(timeout_sec=0.05)
        return predicate()
    finally:
        executor.remove_node(node)


def task_status(ep, step, done=False):
    return status.TaskStatus(episode=ep, family="point_to_block", seed=40 + ep, instruction=f"point at {ep}",
                             low_level_instruction=f"point at {ep}", stage="regular", step=step,
                             success=done, done=done, clip_count=0)


@pytest.mark.parametrize("stop_signal", [signal.SIGTERM, signal.SIGINT])
def test_recorder_writes_every_message_and_closes_on_signal(ros, tmp_path, stop_signal):
    ctx, node = ros
    out = tmp_path / "bags"
    spec = NodeSpec("recorder", node_command("recorder_node", ["-p", f"out_dir:={out}",
                                                               "-p", "diagnostics_period_s:=0.2"]), env=ENV)
    group = ProcessGroup([spec], log_dir=tmp_path / "logs")
    pubs = {t.name: node.create_publisher(t.msg_class(), t.name, qos.by_name(t.qos) if t.qos != "LATENT"
                                          else qos.latent_qos(0.0))
            for t in (topics.TASK_STATUS, topics.ACTION, topics.IMAGE, topics.LATENT)}
    diag = []
    diag_sub = node.create_subscription(topics.DIAGNOSTICS.msg_class(), topics.DIAGNOSTICS.name,
                                        diag.append, qos.STATE)
    try:
        group.start()
        assert spin_until(ctx, node, lambda: all(p.get_subscription_count() > 0 for p in pubs.values())), \
            group.log_tail("recorder")
        spin_until(ctx, node, lambda: False, timeout=0.5)  # let the reader side finish matching too
        bad = topics.TASK_STATUS.msg_class()()  # a status without the "task" entry
        pubs[topics.TASK_STATUS.name].publish(bad)
        sent = {0: {}, 1: {}}
        rgb = np.zeros((18, 32, 3), np.uint8)
        for ep, n in ((0, 6), (1, 4)):
            for step in range(n):
                # stamps from the same (system) clock the recorder receives by, as under sim time
                # all nodes share /clock: unstamped messages (the latent) route by receive time
                t = node.get_clock().now().nanoseconds
                pubs[topics.TASK_STATUS.name].publish(status.status_to_msg(task_status(ep, step, step == n - 1), t))
                pubs[topics.IMAGE.name].publish(codecs.image_to_msg(rgb + step, t))
                pubs[topics.ACTION.name].publish(codecs.action_to_msg([0.01 * step, 0.0], t))
                if step % 3 == 0:
                    z = np.full(8, step, np.float32)
                    pubs[topics.LATENT.name].publish(latent.latent_to_msg(z, t, "abc", ep, step))
                    sent[ep]["planner/act_latent"] = sent[ep].get("planner/act_latent", 0) + 1
                for name in ("task/status", "camera/image_raw", "action"):
                    sent[ep][name] = sent[ep].get(name, 0) + 1
                spin_until(ctx, node, lambda: False, timeout=0.02)
        # a latent with a broken layout is still a message on the topic: recorded as-is (routed by
        # receive time, so into the newest episode), and the recorder keeps going
        broken = topics.LATENT.msg_class()()
        broken.data = [1.0, float("nan")]
        pubs[topics.LATENT.name].publish(broken)
        sent[1]["planner/act_latent"] += 1
        assert spin_until(ctx, node, lambda: any(
            status.diagnostic_values(s).get("malformed_task_status") == "1" for d in diag for s in d.status)), \
            group.log_tail("recorder")
        assert group.running() == ["recorder"]  # a malformed status never kills the recorder
        # it reports that its status subscription has matched ours: the demos start an episode
        # only then, so a bag holds the episode from its first step
        assert int(status.diagnostic_values(diag[-1].status[0])["status_publishers"]) >= 1
        time.sleep(0.5)
        group.signal_one("recorder", stop_signal)
        assert group.wait_any(timeout=15) == "recorder"
    finally:
        codes = group.stop(grace_s=5.0)
        node.destroy_subscription(diag_sub)
        for p in pubs.values():
            node.destroy_publisher(p)
    assert codes == {"recorder": 0}, group.log_tail("recorder")
    paths = bags.find_bags(out)
    assert len(paths) == 2
    for ep, path in enumerate(paths):
        info = bags.read_bag_info(path)
        assert info.episode.episode_id == ep and info.episode.done and info.episode.success
        counts = {name: t["count"] for name, t in info.topics.items()}
        for name in info.carried_over:  # the newest latent of episode 0 opens episode 1's bag
            counts[name] -= 1
        assert counts == sent[ep]
