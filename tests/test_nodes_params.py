"""The shipped YAML parameter files load into the nodes (names match, types validate), and a
node started as a process stops cleanly on SIGTERM."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import rclpy

import nodes_support as ns
from lcb_ros.nodes.planner_node import PlannerNodeConfig
from lcb_ros.nodes.policy_node import PolicyNode
from sim_bridge.node import SimBridgeNode

CONFIG = Path(__file__).resolve().parent.parent / "config"


def _graph_with_params(*files, namespace=""):
    g = ns.Graph.__new__(ns.Graph)
    g.context = rclpy.Context()
    args = ["--ros-args"] + [a for f in files for a in ("--params-file", str(CONFIG / f))]
    if namespace:
        args += ["-r", f"__ns:={namespace}"]
    rclpy.init(args=args, context=g.context)
    g.executor = rclpy.executors.SingleThreadedExecutor(context=g.context)
    g.nodes = []
    return g


def test_yaml_files_configure_the_nodes_in_any_namespace():
    g = _graph_with_params("lcb.yaml", "lcb_sync.yaml", namespace="/robot1")
    try:
        policy = g.add(PolicyNode, ns.tiny_runner())
        sim = g.add(SimBridgeNode, overrides=ns.params(autostart=False))
        assert policy.get_namespace() == "/robot1"
        assert policy.config.sync_every == 40 and policy.config.latent_timeout == 10.0
        assert policy.get_parameter("use_sim_time").value is True
        assert sim.config.lockstep is True and sim.config.image_width == 320
        assert policy.get_clock().ros_time_is_active  # sim time from /clock
    finally:
        g.close()


def test_planner_yaml_section_matches_its_config_fields():
    import yaml

    section = yaml.safe_load((CONFIG / "lcb.yaml").read_text())["/**/planner"]["ros__parameters"]
    assert PlannerNodeConfig(**section).replan_every == 40


def test_sim_bridge_process_exits_cleanly_on_sigterm(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge.node", "--ros-args", "-p", "num_blocks:=4",
         "-p", "image_width:=64", "-p", "image_height:=36"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        line = ""
        while "episode 0" not in line:  # started and stepping
            line = proc.stdout.readline()
            assert line, "node exited early"
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=20)
        assert code == 0, proc.stdout.read()
    finally:
        proc.kill()


def test_bad_parameter_exits_with_code_2_naming_the_value():
    out = subprocess.run([sys.executable, "-m", "sim_bridge.node", "--ros-args", "-p", "real_time_factor:=-3.0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "-3.0" in out.stderr


def test_the_node_traces_the_policy_by_default_with_the_eager_actions(tmp_path):
    import numpy as np
    import torch

    from lcb_ros.nodes.policy_node import PolicyNodeConfig, load_runner
    from lcb_ros.policy import PolicyConfig, PolicyModel

    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny()).save_pretrained(tmp_path)
    traced = load_runner(PolicyNodeConfig(checkpoint=str(tmp_path)))   # the node's default
    eager = load_runner(PolicyNodeConfig(checkpoint=str(tmp_path), trace=False))
    assert traced.config.trace and not eager.config.trace
    rng = np.random.default_rng(0)
    z = rng.standard_normal(eager.latent_dim).astype(np.float32)
    for _ in range(3):
        obs = {"rgb": rng.integers(0, 256, (180, 320, 3), dtype=np.uint8),
               "effector_xy": rng.uniform(0.2, 0.4, 2).astype(np.float32),
               "effector_target_xy": rng.uniform(0.2, 0.4, 2).astype(np.float32)}
        np.testing.assert_allclose(traced.act(obs, z, 0.0).action, eager.act(obs, z, 0.0).action, atol=1e-5)


def test_run_help_lists_every_parameter_with_its_doc_and_the_contract_topics(capsys):
    import argparse
    import dataclasses
    import importlib

    from lcb_ros.cli_runtime import cmd_run
    from lcb_ros.nodes.node_help import NODE_CONFIGS

    for executable, (module, class_name, _) in NODE_CONFIGS.items():
        assert cmd_run(argparse.Namespace(node=executable, ros_args=["--help"])) == 0  # not started
        text = capsys.readouterr().out
        for f in dataclasses.fields(getattr(importlib.import_module(module), class_name)):
            assert f.metadata.get("doc"), f"{class_name}.{f.name} has no doc"
            assert f"  {f.name} " in text and f.metadata["doc"] in text
    cmd_run(argparse.Namespace(node="policy_node", ros_args=["-h"]))
    text = capsys.readouterr().out
    published, subscribed = text.split("subscribes:")
    assert "action (geometry_msgs/msg/Vector3Stamped)\n" in published and "planner/act_latent" in subscribed
    assert "arm_action (std_msgs/msg/Float32MultiArray)  [robot:=panda]" in published
