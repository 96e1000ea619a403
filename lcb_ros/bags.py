"""Episode bags: one rosbag2 bag (MCAP storage, format 9 = Jazzy) per episode, written with `rosbags`.

ROS-free on purpose: the recorder node hands this module raw CDR bytes (a `raw=True`
subscription), so nothing is deserialised on the hot path, and tests can drive it with messages
built from the rosbags Jazzy typestore.

Routing messages into per-episode bags lives in `lcb_ros.runtime.episode_recorder`.

Episode facts (family, instruction, seed, success, steps) live in the bag's `custom_data`
(metadata.yaml) under `lcb.*` keys; `read_bag_info` returns them as an `EpisodeInfo`.
"""
from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterator

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

BAG_VERSION = 9  # rosbag2 metadata version written by Jazzy
CUSTOM_PREFIX = "lcb."
_typestore = None


_msgdefs: dict[str, tuple[str, str]] = {}


def typestore():
    """The Jazzy typestore (message definitions + RIHS01 hashes), built once."""
    global _typestore
    if _typestore is None:
        _typestore = get_typestore(Stores.ROS2_JAZZY)
    return _typestore


def msgdef(msgtype: str) -> tuple[str, str]:
    """(message definition text, RIHS01 hash) of a Jazzy type, cached: generating them takes
    tens of ms per type, which a recorder must not pay while an episode starts."""
    if msgtype not in _msgdefs:
        store = typestore()
        if msgtype not in store.types:
            raise ValueError(f"message type {msgtype!r} is not in the Jazzy typestore")
        _msgdefs[msgtype] = (store.generate_msgdef(msgtype, ros_version=2)[0], store.hash_rihs01(msgtype))
    return _msgdefs[msgtype]


@dataclass
class EpisodeInfo:
    """What a bag's metadata says about its episode."""

    # episode id as published by the sim bridge (monotonic per bridge run)
    episode_id: int
    # task family, e.g. "block_to_block"
    family: str
    # the instruction given to the planner
    instruction: str
    # seed the episode was reset with
    seed: int
    # whether the task's success check passed by the end of the bag
    success: bool = False
    # environment steps taken (last status seen)
    steps: int = 0
    # whether the bridge reported the episode finished before the bag closed
    done: bool = False

    def __post_init__(self):
        for name in ("episode_id", "seed", "steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"EpisodeInfo.{name} must be an int, got {value!r}")
        if self.episode_id < 0 or self.steps < 0:
            raise ValueError(f"EpisodeInfo ids/steps must be >= 0, got episode_id={self.episode_id!r} "
                             f"steps={self.steps!r}")
        if not isinstance(self.family, str) or not self.family:
            raise ValueError(f"EpisodeInfo.family must be a non-empty str, got {self.family!r}")
        if not isinstance(self.instruction, str):
            raise ValueError(f"EpisodeInfo.instruction must be a str, got {self.instruction!r}")

    def to_custom_data(self) -> dict[str, str]:
        # custom_data values must be strings; JSON keeps bools/ints round-trippable
        return {CUSTOM_PREFIX + k: json.dumps(v) for k, v in asdict(self).items()}

    @classmethod
    def from_custom_data(cls, custom: dict[str, str] | None) -> "EpisodeInfo | None":
        custom = custom or {}
        values = {k[len(CUSTOM_PREFIX):]: json.loads(v) for k, v in custom.items()
                  if k.startswith(CUSTOM_PREFIX) and k[len(CUSTOM_PREFIX):] in cls.__dataclass_fields__}
        if "episode_id" not in values:
            return None
        return cls(**values)


class EpisodeBagWriter:
    """One open MCAP bag. Topics are added on first write (type and QoS as offered)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def add_topic(self, topic: str, msgtype: str, qos: list[Qos] | tuple = ()) -> None:
        if topic in self._connections:
            return
        try:
            text, rihs01 = msgdef(msgtype)
        except ValueError as exc:
            raise ValueError(f"{exc} (topic {topic!r})") from None
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, msgdef=text, rihs01=rihs01, offered_qos_profiles=list(qos))
        self.counts[topic] = 0

    def write(self, topic: str, msgtype: str, t_ns: int, cdr: bytes, qos: list[Qos] | tuple = ()) -> None:
        self.add_topic(topic, msgtype, qos)
        self._writer.write(self._connections[topic], int(t_ns), bytes(cdr))
        self.counts[topic] += 1

    def close(self, info: EpisodeInfo | None = None, extra: dict[str, str] | None = None) -> None:
        for key, value in {**(info.to_custom_data() if info else {}), **(extra or {})}.items():
            self._writer.set_custom_data(key, value)
        self._writer.close()


def header_stamp_ns(cdr: bytes) -> int | None:
    """Stamp of a CDR message whose first field is a builtin_interfaces/Time (std_msgs/Header or
    rosgraph_msgs/Clock), read straight from the bytes: int32 sec + uint32 nanosec after the
    4-byte encapsulation header. None if too short or not plain CDR."""
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    order = "little" if cdr[1] == 1 else "big"
    sec = int.from_bytes(cdr[4:8], order, signed=True)
    nsec = int.from_bytes(cdr[8:12], order)
    if sec < 0 or nsec >= 10**9:
        return None
    return sec * 10**9 + nsec


def bag_name(info: EpisodeInfo) -> str:
    family = re.sub(r"[^A-Za-z0-9_]+", "_", info.family)
    return f"ep_{info.episode_id:04d}_{family}_seed{info.seed}"


# -- reading --------------------------------------------------------------------------------------
@dataclass
class BagInfo:
    """Summary of one bag directory."""

    path: str
    episode: EpisodeInfo | None
    # topic -> {"type": msgtype, "count": n}
    topics: dict[str, dict]
    message_count: int
    duration_s: float
    start_ns: int
    # topics whose first message was carried over from the previous episode
    carried_over: list[str]
    custom: dict[str, str]


def is_bag_dir(path: str | Path) -> bool:
    return (Path(path) / "metadata.yaml").is_file()


def find_bags(root: str | Path) -> list[Path]:
    """Bag directories at or below root, sorted by name (episode order)."""
    root = Path(root)
    if not root.exists():
        raise ValueError(f"bag path {str(root)!r} does not exist")
    if is_bag_dir(root):
        return [root]
    return sorted(p.parent for p in root.rglob("metadata.yaml"))


def read_bag_info(path: str | Path) -> BagInfo:
    path = Path(path)
    if not is_bag_dir(path):
        raise ValueError(f"{str(path)!r} is not a rosbag2 bag directory (no metadata.yaml; "
                         f"was the recorder stopped with SIGKILL?)")
    with Reader(path) as reader:
        custom = dict(reader.storage.metadata.custom or {})
        topics = {name: {"type": t.msgtype, "count": t.msgcount} for name, t in reader.topics.items()}
        info = BagInfo(path=str(path), episode=EpisodeInfo.from_custom_data(custom), topics=topics,
                       message_count=reader.message_count, duration_s=reader.duration / 1e9,
                       start_ns=reader.start_time if reader.message_count else 0,
                       carried_over=json.loads(custom.get(CUSTOM_PREFIX + "carried_over", "[]")),
                       custom=custom)
    return info


def iter_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[str, str, int, object]]:
    """(topic, msgtype, t_ns, message) in log-time order, deserialised with the Jazzy typestore."""
    store = typestore()
    with Reader(Path(path)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t_ns, store.deserialize_cdr(raw, conn.msgtype)
