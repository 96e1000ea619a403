"""Start nodes as separate OS processes, forward Ctrl-C / SIGTERM to all of them, collect exit codes.

Why not ros2 launch: launch/launch_ros are not installable here (see platform_notes.md), and the
demo and the multi-process tests need the same start/stop discipline as `lcb launch`.

Each child runs in its own session (process group), so a terminal Ctrl-C reaches only this
supervisor, which then forwards SIGINT to each child in turn and escalates to SIGTERM and SIGKILL
after a grace period. That makes shutdown order and timing ours rather than the terminal's.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

NODE_NAMES = ("planner_node", "policy_node", "sim_bridge_node", "recorder_node")
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """Runs in the child before exec: SIGTERM it when the supervisor dies, even by SIGKILL, so
    no node outlives a killed `lcb launch` / demo / test (children have their own session, so a
    terminal's Ctrl-C would not reach them either)."""
    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class NodeSpec:
    """One child process to supervise."""

    # name used in log prefixes and exit-code reports
    name: str
    # full argv of the child (argv[0] is the program)
    argv: list[str]
    # extra environment variables on top of this process's environment
    env: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"NodeSpec name must be a non-empty identifier, got {self.name!r}")
        if not self.argv:
            raise ValueError(f"NodeSpec {self.name!r} has an empty argv {self.argv!r}")


def node_command(node: str, ros_args: list[str] | None = None, python: str | None = None) -> list[str]:
    """argv that runs NODE's main() in a fresh interpreter through `lcb run`.

    Going through the CLI module (not the `lib/lcb_ros/<exe>` launchers) works in editable
    installs too, where data_files are not installed.
    """
    if node not in NODE_NAMES:
        raise ValueError(f"unknown node {node!r}; expected one of {NODE_NAMES}")
    argv = [python or sys.executable, "-m", "lcb_ros.cli", "run", node]
    if ros_args:
        argv += ["--ros-args", *ros_args]
    return argv


class ProcessGroup:
    """A set of child processes started together and stopped together.

    Output of each child goes either to `log_dir/<name>.log` or, when `log_dir` is None, to this
    process's stdout with a `[name] ` prefix per line (like ros2 launch).
    """

    def __init__(self, specs: list[NodeSpec], log_dir: str | Path | None = None, echo: IO | None = None):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate process names in {names!r}")
        self.specs = list(specs)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.echo = echo if echo is not None else sys.stdout
        self.procs: dict[str, subprocess.Popen] = {}
        self._pumps: list[threading.Thread] = []
        self._logs: list[IO] = []
        self._echo_lock = threading.Lock()

    # -- start --------------------------------------------------------------------------------
    def start(self) -> None:
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for spec in self.specs:
            self.start_one(spec)

    def start_one(self, spec: NodeSpec) -> subprocess.Popen:
        """Start (or restart) one child; the fault test restarts a killed planner this way."""
        old = self.procs.get(spec.name)
        if old is not None and old.poll() is None:
            raise RuntimeError(f"process {spec.name!r} is still running (pid {old.pid})")
        env = {**os.environ, **spec.env, "PYTHONUNBUFFERED": "1"}
        if self.log_dir is not None:
            log = open(self.log_dir / f"{spec.name}.log", "ab")
            self._logs.append(log)
            proc = subprocess.Popen(spec.argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=_die_with_parent)
        else:
            proc = subprocess.Popen(spec.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    preexec_fn=_die_with_parent)
            pump = threading.Thread(target=self._pump, args=(spec.name, proc.stdout), daemon=True)
            pump.start()
            self._pumps.append(pump)
        self.procs[spec.name] = proc
        return proc

    def _pump(self, name: str, stream) -> None:
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            with self._echo_lock:
                print(f"[{name}] {line}", file=self.echo, flush=True)
        stream.close()

    # -- observe ------------------------------------------------------------------------------
    def running(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is None]

    def exit_codes(self) -> dict[str, int | None]:
        """name -> return code (None while running; negative = killed by that signal)."""
        return {n: p.poll() for n, p in self.procs.items()}

    def wait_any(self, timeout: float | None = None, poll_s: float = 0.1) -> str | None:
        """Block until some child exits; return its name, or None on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            for name, proc in self.procs.items():
                if proc.poll() is not None:
                    return name
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(poll_s)

    def log_tail(self, name: str, lines: int = 30) -> str:
        """Last lines of a child's log file (empty when logging to the terminal)."""
        if self.log_dir is None:
            return ""
        path = self.log_dir / f"{name}.log"
        if not path.exists():
            return ""
        return "\n".join(path.read_text("utf-8", "replace").splitlines()[-lines:])

    # -- stop ---------------------------------------------------------------------------------
    def signal_one(self, name: str, sig: int) -> None:
        proc = self.procs.get(name)
        if proc is None:
            raise ValueError(f"no process named {name!r}; have {sorted(self.procs)}")
        if proc.poll() is None:
            proc.send_signal(sig)

    def kill_one(self, name: str, timeout: float = 5.0) -> int | None:
        """SIGKILL one child (no chance to clean up) and reap it; used to test crash recovery."""
        self.signal_one(name, signal.SIGKILL)
        try:
            return self.procs[name].wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, grace_s: float = 10.0, order: list[str] | None = None) -> dict[str, int | None]:
        """SIGINT every child (in `order`, default reverse start order), then SIGTERM, then SIGKILL.

        Returns the exit codes. Safe to call more than once.
        """
        names = order or [s.name for s in reversed(self.specs)]
        names += [n for n in self.procs if n not in names]
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, grace_s / 2), (signal.SIGKILL, 5.0)):
            alive = [n for n in names if n in self.procs and self.procs[n].poll() is None]
            if not alive:
                break
            for n in alive:
                self.procs[n].send_signal(sig)
            deadline = time.monotonic() + wait_s
            for n in alive:
                try:
                    self.procs[n].wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for pump in self._pumps:
            pump.join(timeout=2.0)
        for log in self._logs:
            log.close()
        self._logs.clear()
        return self.exit_codes()

    def stop_before_recorder(self, first: list[str], settle_s: float = 1.5, grace_s: float = 20.0) -> dict:
        """Stop the `first` children (SIGINT, up to 20 s each), wait `settle_s` for the recorder's
        reorder window (their last messages reach the bag), then stop() the rest."""
        present = [n for n in first if n in self.procs]
        for name in present:
            self.signal_one(name, signal.SIGINT)
        for name in present:
            try:
                self.procs[name].wait(timeout=20)
            except subprocess.TimeoutExpired:
                pass  # stop() below escalates
        time.sleep(settle_s)
        return self.stop(grace_s=grace_s)

    def __enter__(self) -> "ProcessGroup":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


class ForwardSignals:
    """Context manager: while active, SIGINT/SIGTERM to this process set `self.requested` instead of
    raising, so the caller can stop its ProcessGroup in an orderly way and exit with a code."""

    def __init__(self):
        self.requested: int | None = None
        self._old = {}

    def _handler(self, signum, _frame):
        self.requested = signum

    def __enter__(self) -> "ForwardSignals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
