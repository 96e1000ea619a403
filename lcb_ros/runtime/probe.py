"""A watcher on a running lcb_ros graph, for `lcb demo` and the multi-process tests.

Runs one rclpy node in its own context, spun by a background thread, that keeps the newest
/diagnostics entry of every node, every task status, and (optionally) every action and latent it
receives, and can start episodes on task/start. All waits are bounded.
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass


@dataclass
class Received:
    """One message as the probe saw it: its stamp (ns) and the decoded payload."""

    stamp_ns: int
    value: object


class GraphProbe:
    def __init__(self, env: dict[str, str], watch_actions: bool = False, watch_latents: bool = False,
                 watch_clock: bool = False, name: str = "lcb_probe"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from lcb_msgs_py import codecs, latent, qos, status, topics

        os.environ.update(env)  # the DDS domain is read when the context initialises
        self._rclpy, self._codecs, self._latent, self._status = rclpy, codecs, latent, status
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.lock = threading.RLock()  # wait_for() predicates call diag(), which locks too
        self.diagnostics: dict[str, dict] = {}          # status name -> {"level", "message", "values"}
        self.diag_history: list[tuple[float, str, dict]] = []  # (wall s, name, entry) for fault timelines
        self.statuses: list[Received] = []
        self.actions: list[Received] = []
        self.latents: list[Received] = []
        self.clock_stamps: list[int] = []
        n = self.node

        def deep(profile):
            # the probe counts messages: a deep reader history so a busy moment never overwrites one
            from rclpy.qos import HistoryPolicy, QoSProfile

            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=500, reliability=profile.reliability,
                              durability=profile.durability)
        self._subs = []
        self._sub(topics.DIAGNOSTICS.msg_class(), topics.DIAGNOSTICS.name, self._on_diag,
                              deep(qos.STATE))
        self._sub(topics.TASK_STATUS.msg_class(), topics.TASK_STATUS.name, self._on_status,
                              deep(topics.qos_for(topics.TASK_STATUS)))
        if watch_actions:
            self._sub(topics.ACTION.msg_class(), topics.ACTION.name, self._on_action,
                                  deep(topics.qos_for(topics.ACTION)))
        if watch_latents:
            self._sub(topics.LATENT.msg_class(), topics.LATENT.name, self._on_latent,
                                  deep(qos.latent_qos(0.0)))
        if watch_clock:
            self._sub(topics.CLOCK.msg_class(), topics.CLOCK.name,
                                  lambda m: self._append(self.clock_stamps, codecs.stamp_to_ns(m.clock)),
                                  deep(topics.qos_for(topics.CLOCK)))
        self.start_pub = n.create_publisher(topics.TASK_START.msg_class(), topics.TASK_START.name,
                                            topics.qos_for(topics.TASK_START))
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(n)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="probe_spin", daemon=True)
        self._thread.start()

    def _sub(self, *args, **kwargs):
        sub = self.node.create_subscription(*args, **kwargs)
        self._subs.append(sub)
        return sub

    # -- callbacks (spin thread) -----------------------------------------------------------------
    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us at close
                if self._stop.is_set():
                    return
                raise

    def _append(self, target: list, value) -> None:
        with self.lock:
            target.append(value)

    def _on_diag(self, msg) -> None:
        now = time.monotonic()
        with self.lock:
            for s in msg.status:
                entry = {"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level),
                         "message": s.message, "values": self._status.diagnostic_values(s)}
                self.diagnostics[s.name] = entry
                self.diag_history.append((now, s.name, entry))

    def _on_status(self, msg) -> None:
        try:
            st, stamp = self._status.status_from_msg(msg)
        except ValueError:
            return
        self._append(self.statuses, Received(stamp, st))

    def _on_action(self, msg) -> None:
        self._append(self.actions, Received(self._codecs.stamp_to_ns(msg.header.stamp),
                                            self._codecs.action_from_msg(msg)))

    def _on_latent(self, msg) -> None:
        try:
            lat = self._latent.latent_from_msg(msg)
        except ValueError:
            return
        self._append(self.latents, Received(lat.stamp_ns, lat))

    # -- queries (any thread) --------------------------------------------------------------------
    def wait_for(self, predicate, timeout: float, poll_s: float = 0.05) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if predicate():
                    return True
            time.sleep(poll_s)
        with self.lock:
            return bool(predicate())

    def diag(self, node: str) -> dict | None:
        """Newest /diagnostics entry of node `node` (e.g. 'policy'), or None."""
        with self.lock:
            return self.diagnostics.get(f"lcb_ros/{node}")

    def diag_value(self, node: str, key: str, default=None):
        entry = self.diag(node)
        return default if entry is None else entry["values"].get(key, default)

    def recorder_hears_status(self) -> bool:
        """The recorder's newest report says its task/status subscription has matched a publisher
        (so a bag it opens holds the episode from its first step)."""
        try:
            return int(self.diag_value("recorder", "status_publishers", 0) or 0) >= 1
        except ValueError:
            return False

    def wait_for_nodes(self, nodes, timeout: float) -> bool:
        return self.wait_for(lambda: all(f"lcb_ros/{n}" in self.diagnostics for n in nodes), timeout)

    def start_episode(self, family: str, seed: int, timeout: float = 30.0) -> None:
        """Publish 'FAMILY SEED' on task/start once the sim bridge listens."""
        # discovery is not symmetric in time: also wait until every topic the probe watches has
        # matched its publisher, or the episode's first statuses could be missed
        ready = lambda: self.start_pub.get_subscription_count() > 0 and all(  # noqa: E731
            sub.get_publisher_count() > 0 for sub in self._subs)
        if not self.wait_for(ready, timeout):
            missing = [sub.topic_name for sub in self._subs if sub.get_publisher_count() == 0]
            raise TimeoutError(f"after {timeout:.0f} s: task/start has {self.start_pub.get_subscription_count()} "
                               f"subscribers; no publisher yet on {missing}")
        self.start_pub.publish(self.start_pub.msg_type(data=f"{family} {seed}"))

    def episode_status(self, episode: int) -> list[Received]:
        with self.lock:
            return [r for r in self.statuses if r.value.episode == episode]

    def wait_episode_done(self, episode: int, timeout: float):
        """The final TaskStatus of `episode`, or None on timeout."""
        done = lambda: any(r.value.episode == episode and r.value.done for r in self.statuses)  # noqa: E731
        if not self.wait_for(done, timeout):
            return None
        return [r for r in self.episode_status(episode) if r.value.done][0]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
