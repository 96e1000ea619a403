"""Route raw messages into one bag per episode, by time, tolerant of cross-topic arrival order.

DDS orders messages per topic, not across topics: the first image of episode N can arrive before
the task status that announces N, and the last action of episode N-1 (it answers N-1's final
observation) after it. So each message has a *route time* — its header stamp when it has one
(images, poses, actions, status, /clock; the action's stamp is the observation it answers), else
its receive time (strings, and the latent, whose planning stamp can be seconds older than its
arrival) — and it belongs to the episode whose first status
stamp is the latest one <= route time. Messages wait `reorder_window_s` of wall time before they are
committed, so the status of a new episode has arrived by then.

A bag spans its episode's first status up to the next episode's start (the policy keeps acting
after `done`; those messages stay with their episode). Messages before the first episode are
counted in `dropped_outside_episode`. Latched topics (transient-local: latent, instruction, reply,
camera info) and the task/start request are copied into each new bag from the newest value routed
before the episode's start, so every bag is self-contained (the sim bridge publishes an episode's
instruction just before its first status, so it routes before the start and arrives as a copy);
the copied topics are listed in `lcb.carried_over`. At most
two bags are open (the newest and its predecessor, until the window passes), which bounds the
loss on a hard crash; close() commits everything and closes all bags.
"""
from __future__ import annotations

import json
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from lcb_ros.bags import CUSTOM_PREFIX, EpisodeBagWriter, EpisodeInfo, bag_name


@dataclass
class RecorderStats:
    """Counters the recorder node reports in /diagnostics."""

    bags_closed: int = 0
    messages_written: int = 0
    # routed before the first episode's start
    dropped_outside_episode: int = 0
    # routed to an episode whose bag was already closed (arrived later than the reorder window)
    dropped_late: int = 0
    closed_paths: list[str] = field(default_factory=list)


@dataclass
class _Episode:
    info: EpisodeInfo
    start_ns: int
    opened_wall_s: float
    bag: EpisodeBagWriter | None
    carried_ns: dict[str, int]  # latched topic -> route time of the newest copy carried in


@dataclass
class _Pending:
    wall_s: float
    topic: str
    msgtype: str
    log_ns: int
    route_ns: int
    cdr: bytes
    qos: object


class EpisodeRecorder:
    """ROS-free core of recorder_node (see the module doc)."""

    def __init__(self, out_dir: str | Path, latched_topics: tuple[str, ...] = (), reorder_window_s: float = 1.0):
        if not reorder_window_s >= 0.0:
            raise ValueError(f"reorder_window_s must be >= 0, got {reorder_window_s!r}")
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.latched_topics = set(latched_topics)
        self.window_s = float(reorder_window_s)
        self.stats = RecorderStats()
        self._episodes: list[_Episode] = []      # open episodes, oldest first (at most two)
        self._pending: deque[_Pending] = deque()
        self._latched: dict[str, _Pending] = {}  # newest committed message per latched topic
        self._first_start_ns: int | None = None    # start of the first episode since a time reset

    @property
    def bag_path(self) -> Path | None:
        """The newest episode's bag."""
        return self._episodes[-1].bag.path if self._episodes else None

    @property
    def info(self) -> EpisodeInfo | None:
        return self._episodes[-1].info if self._episodes else None

    def on_status(self, info: EpisodeInfo, stamp_ns: int, wall_s: float) -> None:
        """A decoded task status (call before on_message for the same status message)."""
        newest = self._episodes[-1] if self._episodes else None
        if newest is not None and newest.info.episode_id == info.episode_id and stamp_ns >= newest.start_ns:
            newest.info = info
            return
        if newest is not None and stamp_ns < newest.start_ns:
            # time went backwards (a restarted bridge restarts sim time): nothing routes across
            self._commit_until(float("inf"))
            self._close_all()
            self._first_start_ns = None
        if self._first_start_ns is None:
            self._first_start_ns = int(stamp_ns)
        self._open(info, stamp_ns, wall_s)

    def on_message(self, topic: str, msgtype: str, log_ns: int, route_ns: int | None, cdr: bytes,
                   qos=(), wall_s: float = 0.0) -> None:
        self._pending.append(_Pending(wall_s, topic, msgtype, int(log_ns),
                                      int(log_ns if route_ns is None else route_ns), bytes(cdr), qos))
        self.flush(wall_s)

    def flush(self, wall_s: float) -> None:
        """Commit messages older than the reorder window; close bags nothing can reach anymore."""
        self._commit_until(wall_s - self.window_s)
        while len(self._episodes) > 1 and self._episodes[1].opened_wall_s <= wall_s - self.window_s:
            self._close(self._episodes.pop(0))

    def close(self) -> list[Path]:
        """Commit everything and close every open bag; returns the closed paths."""
        self._commit_until(float("inf"))
        return self._close_all()

    # -- internals ---------------------------------------------------------------------------
    def _commit_until(self, horizon_s: float) -> None:
        while self._pending and self._pending[0].wall_s <= horizon_s:
            self._commit(self._pending.popleft())

    def _commit(self, m: _Pending) -> None:
        if m.topic in self.latched_topics:
            old = self._latched.get(m.topic)
            if old is None or m.route_ns >= old.route_ns:
                self._latched[m.topic] = m
            self._carry_late(m)
        target = None
        for ep in reversed(self._episodes):
            if ep.start_ns <= m.route_ns:
                target = ep
                break
        if target is None:
            if self._first_start_ns is not None and m.route_ns >= self._first_start_ns:
                self.stats.dropped_late += 1
            else:
                self.stats.dropped_outside_episode += 1
            return
        target.bag.write(m.topic, m.msgtype, m.log_ns, m.cdr, m.qos)
        self.stats.messages_written += 1

    def _open(self, info: EpisodeInfo, start_ns: int, wall_s: float) -> None:
        while len(self._episodes) > 1:  # keep at most the predecessor of the new episode open
            self._close(self._episodes.pop(0))
        path = self.out_dir / bag_name(info)
        suffix = 1
        while path.exists():  # a restarted bridge reuses episode ids: never overwrite a bag
            path = self.out_dir / f"{bag_name(info)}_{suffix}"
            suffix += 1
        bag = EpisodeBagWriter(path)
        carry: dict[str, _Pending] = {}
        for m in [*self._latched.values(), *(p for p in self._pending if p.topic in self.latched_topics)]:
            if m.route_ns < start_ns and (m.topic not in carry or m.route_ns >= carry[m.topic].route_ns):
                carry[m.topic] = m
        for m in carry.values():
            bag.write(m.topic, m.msgtype, m.log_ns, m.cdr, m.qos)
        self._episodes.append(_Episode(info, int(start_ns), wall_s, bag,
                                       {t: m.route_ns for t, m in carry.items()}))

    def _carry_late(self, m: _Pending) -> None:
        """A latched message that routes before an open episode's start but reached the recorder
        after that episode opened: receive-time routing uses the recorder's own sim clock, which
        can lag the bridge's, so the episode's instruction may arrive after the status that began
        it. The episode should have carried it: copy it in now, unless it carried something newer."""
        for ep in self._episodes:
            if m.route_ns < ep.start_ns and m.route_ns > ep.carried_ns.get(m.topic, -1):
                ep.bag.write(m.topic, m.msgtype, m.log_ns, m.cdr, m.qos)
                ep.carried_ns[m.topic] = m.route_ns

    def _close(self, ep: _Episode) -> Path:
        ep.bag.close(ep.info, {CUSTOM_PREFIX + "carried_over": json.dumps(sorted(ep.carried_ns))})
        self.stats.bags_closed += 1
        self.stats.closed_paths.append(str(ep.bag.path))
        return ep.bag.path

    def _close_all(self) -> list[Path]:
        paths = [self._close(ep) for ep in self._episodes]
        self._episodes.clear()
        return paths
