"""`lcb bag render`: each frame of a bag gets the request, the reply it was taken under, its step
(matched by stamp), HOLD for a zero action and SUCCESS; a bag with no frames is named.
`lcb bag echo`: a recorded topic printed as `lcb topic echo` prints it live."""
import json

import numpy as np
import pytest
from PIL import Image
from rclpy.serialization import serialize_message

from lcb_msgs_py import codecs, status, topics
from lcb_ros import bags
from lcb_ros.runtime.bag_echo import bag_echo
from lcb_ros.runtime.bag_render import episode_frames, render_bag

MS = 10**6


def write(writer, topic, t_ns, msg):
    writer.write(topic, topics.BY_NAME[topic].type_name, t_ns, serialize_message(msg))


def task_status(step, success=False):
    return status.TaskStatus(episode=1, family="block_to_block", seed=4, instruction="push the red moon",
                             low_level_instruction="push the red moon", stage="regular", step=step,
                             success=success, done=success, clip_count=0)


@pytest.fixture
def bag(tmp_path):
    """Three steps at 100 ms. The reply before the episode is carried over; a new reply lands
    between steps 1 and 2. The frame of each step is logged before that step's status."""
    path = tmp_path / "ep_0001"
    writer = bags.EpisodeBagWriter(path)
    write(writer, "planner/reply", 500 * MS, topics.REPLY.msg_class()(data="Sure, I will push the blue cube <ACT>."))
    for step in range(3):
        t = (1000 + 100 * step) * MS
        write(writer, "camera/image_raw", t, codecs.image_to_msg(np.full((18, 32, 3), 40 * step, np.uint8), t))
        write(writer, "task/status", t + 1, status.status_to_msg(task_status(step, success=step == 2), t))
        write(writer, "action", t + 2, codecs.action_to_msg([0.0, 0.0] if step == 0 else [0.01, 0.0], t))
        if step == 1:
            write(writer, "planner/reply", t + 3, topics.REPLY.msg_class()(data="Sure, I will push the red moon <ACT>."))
    writer.close(extra={bags.CUSTOM_PREFIX + "carried_over": json.dumps(["planner/reply"])})
    return path


def test_each_frame_carries_what_the_runtime_saw_then(bag):
    lines = [f.lines() for f in episode_frames(bag)]
    assert lines == [
        ["push the red moon", "planner: Sure, I will push the blue cube <ACT>. (a reply from before this episode)",
         "step 0  HOLD"],
        ["push the red moon", "planner: Sure, I will push the blue cube <ACT>. (a reply from before this episode)",
         "step 1"],
        ["push the red moon", "planner: Sure, I will push the red moon <ACT>.", "step 2  SUCCESS"],
    ]


def test_gif_and_png_strip(bag, tmp_path):
    gif = Image.open(render_bag(bag, tmp_path / "ep.gif"))
    assert gif.n_frames == 3 and gif.info["duration"] == 100   # the camera's 10 Hz, real time
    assert Image.open(render_bag(bag, tmp_path / "ep.png", every=2)).width == 2 * 32


@pytest.mark.parametrize("out, every, named", [("ep.jpg", 1, "'.*ep.jpg'"), ("ep.gif", 0, "every.*0")])
def test_bad_requests_name_the_value(bag, tmp_path, out, every, named):
    with pytest.raises(ValueError, match=named):
        render_bag(bag, tmp_path / out, every=every)


def test_a_bag_without_frames_is_named(tmp_path):
    path = tmp_path / "empty"
    writer = bags.EpisodeBagWriter(path)
    write(writer, "planner/reply", MS, topics.REPLY.msg_class()(data="hello"))
    writer.close()
    with pytest.raises(ValueError, match="'.*empty' holds no camera frames"):
        episode_frames(path)


def test_bag_echo_prints_each_message_under_its_log_time(bag, capsys):
    assert bag_echo(bag, "planner/reply") == 0
    assert capsys.readouterr().out == ("# log time 0.500 s\ndata: Sure, I will push the blue cube <ACT>.\n---\n"
                                       "# log time 1.100 s\ndata: Sure, I will push the red moon <ACT>.\n---\n")
    bag_echo(bag, "action", count=1)
    assert capsys.readouterr().out.count("---") == 1
    with pytest.raises(ValueError, match="has no topic 'planner/replies'.*'planner/reply'"):
        bag_echo(bag, "planner/replies")
