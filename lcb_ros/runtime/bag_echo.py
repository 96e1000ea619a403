"""`lcb bag echo BAG TOPIC`: a recorded topic's messages as YAML, each under its log time.

`lcb topic echo` for a bag: what the planner replied at each re-plan (`planner/reply`), the
statuses of an episode, the latents' layouts. Messages are deserialised with rclpy's own classes,
so they print exactly as `lcb topic echo` prints them live.
"""
from __future__ import annotations

from pathlib import Path


def bag_echo(path: str | Path, topic: str, count: int = 0, full: bool = False) -> int:
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    from lcb_ros import bags
    from lcb_ros.runtime.topic_tools import message_class, to_plain, to_yaml

    if not bags.is_bag_dir(path):
        raise ValueError(f"{str(path)!r} is not a rosbag2 bag directory (no metadata.yaml)")
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise ValueError(f"bag {str(path)!r} has no topic {topic!r}; it has {sorted(reader.topics)}")
        cls = message_class(conns[0].msgtype)
        printed = 0
        for _, t_ns, raw in reader.messages(connections=conns):
            print(f"# log time {t_ns / 1e9:.3f} s")
            print(to_yaml(to_plain(deserialize_message(bytes(raw), cls), full)), "---", sep="\n")
            printed += 1
            if count and printed >= count:
                break
    return 0
