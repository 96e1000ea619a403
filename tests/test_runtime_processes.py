"""Process supervision used by `lcb launch`, `lcb demo` and the multi-process tests."""
import io
import signal
import sys
import time

import pytest

from lcb_ros.runtime.paths import config_file, share_dirs
from lcb_ros.runtime.processes import NodeSpec, ProcessGroup, node_command

# A child that exits 0 on SIGINT after printing, like a node with a clean-shutdown handler.
POLITE = ("import signal, sys, time\n"
          "signal.signal(signal.SIGINT, lambda *a: (print('bye', flush=True), sys.exit(0)))\n"
          "print('up', flush=True)\n"
          "while True: time.sleep(0.05)\n")
# A child that ignores SIGINT and SIGTERM: only SIGKILL stops it.
STUBBORN = ("import signal, time\n"
            "signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "print('up', flush=True)\n"
            "while True: time.sleep(0.05)\n")


def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_sigint_reaches_every_child_and_codes_are_collected(tmp_path):
    group = ProcessGroup([NodeSpec("a", [sys.executable, "-c", POLITE]),
                          NodeSpec("b", [sys.executable, "-c", POLITE])], log_dir=tmp_path)
    try:
        group.start()
        assert wait_for(lambda: all("up" in group.log_tail(n) for n in "ab"))
        assert sorted(group.running()) == ["a", "b"]
    finally:
        codes = group.stop(grace_s=5.0)
    assert codes == {"a": 0, "b": 0}
    assert group.log_tail("a").splitlines()[-1] == "bye"


def test_stop_escalates_to_sigkill_for_a_child_that_ignores_signals(tmp_path):
    group = ProcessGroup([NodeSpec("stubborn", [sys.executable, "-c", STUBBORN])], log_dir=tmp_path)
    group.start()
    try:
        assert wait_for(lambda: "up" in group.log_tail("stubborn"))
    finally:
        codes = group.stop(grace_s=0.5)
    assert codes == {"stubborn": -signal.SIGKILL}


def test_output_is_prefixed_and_a_killed_child_can_be_restarted():
    out = io.StringIO()
    spec = NodeSpec("node", [sys.executable, "-c", POLITE])
    group = ProcessGroup([spec], echo=out)
    try:
        group.start()
        assert wait_for(lambda: "[node] up" in out.getvalue())
        assert group.kill_one("node") == -signal.SIGKILL
        assert group.wait_any(timeout=1.0) == "node"
        group.start_one(spec)
        assert wait_for(lambda: out.getvalue().count("[node] up") == 2)
        with pytest.raises(RuntimeError, match="still running"):
            group.start_one(spec)
    finally:
        assert group.stop(grace_s=5.0) == {"node": 0}


def test_bad_specs_and_node_names_are_rejected():
    with pytest.raises(ValueError, match="'bad name'"):
        NodeSpec("bad name", ["x"])
    with pytest.raises(ValueError, match="empty argv"):
        NodeSpec("ok", [])
    with pytest.raises(ValueError, match="duplicate"):
        ProcessGroup([NodeSpec("a", ["x"]), NodeSpec("a", ["y"])])
    with pytest.raises(ValueError, match="'teleop_node'"):
        node_command("teleop_node")
    argv = node_command("policy_node", ["-p", "rate_hz:=5.0"])
    assert argv[1:] == ["-m", "lcb_ros.cli", "run", "policy_node", "--ros-args", "-p", "rate_hz:=5.0"]


def test_config_files_are_found_in_a_checkout():
    assert share_dirs(), "no share dir with config/ found"
    with pytest.raises(ValueError, match="no_such.yaml"):
        config_file("no_such.yaml")


def test_children_die_with_a_killed_supervisor(tmp_path):
    pid_file = tmp_path / "child.pid"
    supervisor = (
        "import sys, time\n"
        "from lcb_ros.runtime.processes import NodeSpec, ProcessGroup\n"
        f"g = ProcessGroup([NodeSpec('c', [sys.executable, '-c', {POLITE!r}])], log_dir={str(tmp_path)!r})\n"
        "g.start()\n"
        f"open({str(pid_file)!r}, 'w').write(str(g.procs['c'].pid))\n"
        "time.sleep(60)\n")
    import os
    import subprocess

    sup = subprocess.Popen([sys.executable, "-c", supervisor])
    try:
        assert wait_for(lambda: pid_file.exists() and pid_file.read_text() != "")
        child = int(pid_file.read_text())
        assert wait_for(lambda: "up" in (tmp_path / "c.log").read_text())
        sup.kill()  # SIGKILL: no chance to stop its children
        sup.wait(5)

        def gone():
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                return True
            # a zombie (reparented, not yet reaped) counts as gone
            return open(f"/proc/{child}/stat").read().split()[2] == "Z"
        assert wait_for(gone, timeout=10.0)
    finally:
        sup.kill()


def test_launch_overrides_win_over_node_sections_of_the_shipped_params(tmp_path):
    """rcl files `-p` under `/**`, which loses to `/**/policy:` in lcb.yaml: overrides go in a
    later params file with the same node-specific key instead."""
    import yaml

    from lcb_ros.runtime.launch import parse_param_overrides, system_specs

    config = tmp_path / "config"
    config.mkdir()
    (config / "lcb.yaml").write_text("/**/policy:\n  ros__parameters:\n    rate_hz: 10.0\n")
    (config / "lcb_sync.yaml").write_text("/**/policy:\n  ros__parameters:\n    sync_every: 40\n")
    params = parse_param_overrides(["policy_node:rate_hz:=5.0", "policy_node:checkpoint:=/a:b"])
    specs = system_specs(["policy_node"], params=params, record_dir=tmp_path / "bags", config_dir=config,
                         overrides_dir=tmp_path / "p")
    assert [s.name for s in specs] == ["policy_node", "recorder_node"]
    files = [a for s in specs[:1] for i, a in enumerate(s.argv) if s.argv[i - 1] == "--params-file"]
    assert files[0] == str(config / "lcb.yaml") and len(files) == 2  # no sync file unless asked
    override = yaml.safe_load(open(files[1]))["/**/policy"]["ros__parameters"]
    assert override == {"use_sim_time": True, "rate_hz": 5.0, "checkpoint": "/a:b"}
    rec = yaml.safe_load(open(tmp_path / "p" / "recorder_node.overrides.yaml"))["/**/recorder"]
    assert rec["ros__parameters"]["out_dir"] == str((tmp_path / "bags").resolve())
    sync = system_specs(["policy_node"], config_dir=config, overrides_dir=tmp_path / "q", sync=True)
    assert str(config / "lcb_sync.yaml") in sync[0].argv
    with pytest.raises(ValueError, match="'policy:rate_hz:=1'"):
        parse_param_overrides(["policy:rate_hz:=1"])
    with pytest.raises(ValueError, match="nowhere"):
        system_specs(["policy_node"], config_dir=tmp_path / "nowhere")


# A real node main (run_node) with an idle node: how every lcb_ros node starts and stops.
IDLE_NODE = ("import rclpy\n"
             "from lcb_ros.nodes.common import run_node\n"
             "def make():\n"
             "    node = rclpy.create_node('idle')\n"
             "    print('up', flush=True)\n"
             "    return node\n"
             "raise SystemExit(run_node(make))\n")


def test_a_node_prints_its_stacks_on_sigusr1_and_still_stops_cleanly(tmp_path):
    pytest.importorskip("rclpy")
    from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env

    env = private_graph_env(pick_domain_id(seed=41))
    group = ProcessGroup([NodeSpec("idle", [sys.executable, "-c", IDLE_NODE], env=env)], log_dir=tmp_path)
    try:
        group.start()
        assert wait_for(lambda: "up" in group.log_tail("idle"), timeout=30.0), group.log_tail("idle")
        group.signal_one("idle", signal.SIGUSR1)
        # what a user sends to a node that seems stuck: where each thread is, and the node goes on
        assert wait_for(lambda: "Current thread" in group.log_tail("idle", 60)), group.log_tail("idle", 60)
        assert group.running() == ["idle"]
        codes = group.stop(grace_s=10.0)
    finally:
        group.stop(grace_s=2.0)
    assert codes == {"idle": 0}, group.log_tail("idle", 60)
