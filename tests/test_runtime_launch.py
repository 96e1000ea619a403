"""Multi-process runs of the whole system (sim bridge + policy + planner with tiny models +
recorder, sim time), each node in its own process as `lcb launch` starts them.

1. One episode: the planner publishes at its configured period and the policy at its rate (ROS
   time), each action answers the newest observation, the bag holds every published message and
   reads back with rosbags and with the mcap reader.
2. Fault: the planner is killed mid-episode -> the policy holds within latent_timeout and reports
   it; the planner restarts -> the policy acts on the new (transient-local) latent again.
"""
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")

from lcb_ros import bags  # noqa: E402
from lcb_ros.runtime.launch import system_specs  # noqa: E402
from lcb_ros.runtime.probe import GraphProbe  # noqa: E402
from lcb_ros.runtime.processes import ProcessGroup  # noqa: E402
from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env  # noqa: E402

CAMERA = ("image_width:=64", "image_height:=36")
STEP_S = 0.1                  # control period of the pushing sim (10 Hz)
REPLAN_EVERY = 10             # planner period = 1.0 s of ROS time
PLAN_SLACK_STEPS = 4          # a plan may be stamped this many frames after the one it asked for (< N/2)
POLICY_HZ = 10.0
STARTUP_S = 180.0             # four python processes importing torch on two shared cores


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """policy/ and planner/ dirs of tiny models; the planner is trained to say 'Sure, <ACT>.'."""
    import torch

    from conftest_planner import make_tiny_llm_dir, tiny_planner_config
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.prompting import pad_batch, training_example
    from lcb_ros.policy import PolicyConfig, PolicyModel

    root = tmp_path_factory.mktemp("tiny_ckpt")
    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny(latent_dim=16, image_width=32, image_height=18)).save_pretrained(root / "policy")
    model = LCBPlanner.build(tiny_planner_config(make_tiny_llm_dir(root / "llm")))
    cfg = model.config
    turns = [{"role": "user", "content": "Can you point at the red moon?"},
             {"role": "assistant", "content": cfg.short_draft}]
    ex = training_example(model.tokenizer, cfg.system_prompt("short"), turns, cfg.num_image_tokens,
                          cfg.max_prompt_tokens)
    batch = pad_batch([ex], model.tokenizer.pad_token_id)
    images = torch.rand(1, 3, cfg.image_height, cfg.image_width)
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-2)
    for _ in range(40):
        model(batch["input_ids"], batch["attention_mask"], images, batch["labels"])["lm_loss"].backward()
        opt.step()
        opt.zero_grad()
    model.save_pretrained(root / "planner")
    return root


def start_system(tmp_path, ckpt, domain_seed, max_steps, latent_timeout, record=True):
    env = private_graph_env(pick_domain_id(seed=domain_seed))
    params = {
        # Real time (factor 1): the rates below are asserted in ROS time, which the nodes can only
        # keep while the CPU keeps up; at factor 2 a busy 2-core machine made the policy miss ticks
        # (6.4 Hz against 10). This test checks the schedule, not the machine's speed.
        "sim_bridge_node": ["real_time_factor:=1.0", "autostart:=false", f"max_steps:={max_steps}",
                            "diagnostics_period:=0.5", *CAMERA],
        "policy_node": [f"checkpoint:={ckpt / 'policy'}", f"rate_hz:={POLICY_HZ}", f"latent_timeout:={latent_timeout}",
                        "diagnostics_period:=0.5", "num_threads:=1", *CAMERA],
        "planner_node": [f"checkpoint:={ckpt / 'planner'}", f"replan_every:={REPLAN_EVERY}",
                         "diagnostics_period:=0.5", *CAMERA],
        "recorder_node": ["diagnostics_period_s:=0.5"],
    }
    specs = system_specs(params=params, sim_time=True, record_dir=tmp_path / "bags" if record else None,
                         overrides_dir=tmp_path / "params", env={**env, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"})
    group = ProcessGroup(specs, log_dir=tmp_path / "logs")
    probe = GraphProbe(env, watch_actions=True, watch_latents=True, watch_clock=True)
    group.start()
    return group, probe


def wait_up(probe, group, nodes, timeout=STARTUP_S):
    """All nodes report on /diagnostics; False at once if a process died."""
    names = [f"lcb_ros/{n}" for n in nodes]
    return probe.wait_for(lambda: all(n in probe.diagnostics for n in names)
                          or len(group.running()) < len(group.procs), timeout) and \
        len(group.running()) == len(group.procs)


def logs(group):
    return "\n".join(f"--- {n}\n{group.log_tail(n, 15)}" for n in group.procs)


def stop_nodes_then_recorder(group):
    for name in ("planner_node", "policy_node", "sim_bridge_node"):
        group.signal_one(name, signal.SIGINT)
    for name in ("planner_node", "policy_node", "sim_bridge_node"):
        try:
            group.procs[name].wait(timeout=20)
        except subprocess.TimeoutExpired:  # say where it is stuck (run_node dumps stacks on SIGUSR1)
            group.signal_one(name, signal.SIGUSR1)
            time.sleep(1.0)
            raise AssertionError(f"{name} still running 20 s after SIGINT:\n{group.log_tail(name, 60)}") from None
    time.sleep(1.5)  # longer than the recorder's reorder window: everything in flight is routed
    return group.stop(grace_s=15.0)


def test_one_episode_rates_causality_and_complete_bag(tmp_path, tiny_checkpoint):
    group, probe = start_system(tmp_path, tiny_checkpoint, os.getpid() + 11, max_steps=60, latent_timeout=10.0)
    try:
        assert wait_up(probe, group, ["sim_bridge", "policy", "planner", "recorder"]), logs(group)
        probe.start_episode("point_to_block", 3)
        final = probe.wait_episode_done(0, timeout=120.0)
        assert final is not None, logs(group)
        time.sleep(1.5)  # three diagnostics periods: the counters below are final (system idle)
        diag = {n: probe.diag(n)["values"] for n in ("sim_bridge", "policy", "planner")}
        codes = stop_nodes_then_recorder(group)
    finally:
        group.stop(grace_s=5.0)
        probe.close()
    assert all(c == 0 for c in codes.values()), (codes, logs(group))

    (bag,) = bags.find_bags(tmp_path / "bags")
    info = bags.read_bag_info(bag)
    assert info.episode.family == "point_to_block" and info.episode.seed == 3
    assert info.episode.steps == final.value.step and info.episode.done

    # every published message is in the bag (publisher-side counters from /diagnostics)
    observations = int(diag["sim_bridge"]["steps"]) + int(diag["sim_bridge"]["episodes"])
    counts = {name: t["count"] for name, t in info.topics.items()}
    s0 = probe.episode_status(0)[0].stamp_ns
    expected = {"camera/image_raw": observations, "ee_pose": observations, "ee_target": observations,
                "task/status": observations, "camera/camera_info": 1, "instruction": 1, "task/start": 1,
                "action": int(diag["policy"]["actions"]), "planner/reply": int(diag["planner"]["plans"]),
                "planner/act_latent": int(diag["planner"]["latent_seq"]) + 1,
                "/clock": sum(1 for s in probe.clock_stamps if s >= s0)}
    assert counts == expected

    messages = list(bags.iter_messages(bag))  # every message deserialises with rosbags
    assert len(messages) == info.message_count == sum(expected.values())
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(next(Path(bag).glob("*.mcap")), "rb") as f:
        decoded = [ch.topic for _, ch, _, _ in make_reader(f, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages()]
    assert {t: decoded.count(t) for t in set(decoded)} == expected

    by_topic = {}
    for topic, _, log_ns, msg in messages:
        by_topic.setdefault(topic, []).append((log_ns, msg))
    # planner period in ROS time. Plans are scheduled at steps 0, N, 2N, ... (planning stamp =
    # that step's observation); an instruction arriving with the episode may add one extra plan.
    from lcb_msgs_py.latent import latent_from_msg

    # The worker plans from the newest image once it is free, so under load a plan requested at
    # step kN can be stamped a frame or two later: a plan counts for period k if its stamp is
    # within PLAN_SLACK_STEPS of kN.
    latents = [(t, latent_from_msg(m)) for t, m in by_topic["planner/act_latent"]]
    period_ns = round(REPLAN_EVERY * STEP_S * 1e9)
    scheduled = {}
    for t, lat in latents:
        k, rem = divmod(lat.stamp_ns - s0, period_ns)
        if rem <= round(PLAN_SLACK_STEPS * STEP_S * 1e9):
            scheduled.setdefault(k, t)
    last_k = (final.stamp_ns - s0) // period_ns
    assert sorted(scheduled) == list(range(last_k + (final.value.step % REPLAN_EVERY != 0))), latents
    # publish times (sim clock at the recorder) from the 2nd scheduled plan on; the first one
    # also pays the planner's one-off warm-up
    publish = [scheduled[k] for k in sorted(scheduled)[1:]]
    assert len(publish) >= 3
    period = (publish[-1] - publish[0]) / (len(publish) - 1) * 1e-9
    assert period == pytest.approx(REPLAN_EVERY * STEP_S, rel=0.10)
    # policy rate in ROS time, +-10 %
    action_log = [t for t, _ in by_topic["action"]]
    rate = (len(action_log) - 1) / ((action_log[-1] - action_log[0]) * 1e-9)
    assert rate == pytest.approx(POLICY_HZ, rel=0.10)
    # each action answers an observation that had been published, never an older one than the last
    image_log = {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: t for t, m in by_topic["camera/image_raw"]}
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in by_topic["action"]]
    assert all(s in image_log for s in stamps)
    assert all(b > a for a, b in zip(stamps, stamps[1:])), "an action answered an older observation"
    # Log times are no test of causality: the recorder logs on receipt, stamped by its own sim
    # clock, which lags the bridge's by the /clock messages still in flight. The two checks above
    # are the causal ones: every action answers a published observation, never an older one.
    assert len(set(stamps)) >= 0.9 * len(image_log), "the policy skipped observations"
    assert np.isfinite([m.vector.x for _, m in by_topic["action"]]).all()


def test_planner_killed_policy_holds_then_resumes_on_restart(tmp_path, tiny_checkpoint):
    timeout_s = 1.0  # latent_timeout, ROS seconds
    group, probe = start_system(tmp_path, tiny_checkpoint, os.getpid() + 23, max_steps=2000,
                                latent_timeout=timeout_s, record=False)
    try:
        assert wait_up(probe, group, ["sim_bridge", "policy", "planner"]), logs(group)
        probe.start_episode("block_to_block", 5)
        acting = lambda: probe.diag("policy") is not None and probe.diag("policy")["message"].startswith("acting")  # noqa: E731
        assert probe.wait_for(lambda: len(probe.latents) >= 3 and acting(), 60.0), logs(group)

        assert group.kill_one("planner_node") == -signal.SIGKILL  # no chance to say goodbye
        holding = lambda: probe.diag_value("policy", "holds[stale_latent]", "0") not in ("0", None)  # noqa: E731
        assert probe.wait_for(lambda: holding() and "stale_latent" in probe.diag("policy")["message"], 30.0), \
            logs(group)
        with probe.lock:  # read only now: a latent sent just before the kill may still have been in flight
            last_latent = probe.latents[-1].stamp_ns
            after = [a for a in probe.actions if a.stamp_ns > last_latent]
        first_hold = next(a.stamp_ns for a in after if not np.any(a.value))
        # holds start within latent_timeout of the newest latent's planning stamp (+1 step of slack
        # for the policy timer's phase), and every later action until a restart is a hold
        assert (first_hold - last_latent) * 1e-9 <= timeout_s + STEP_S + 1e-6
        assert all(not np.any(a.value) for a in after if a.stamp_ns >= first_hold)
        assert group.running() == ["sim_bridge_node", "policy_node"]

        restart_after = probe.actions[-1].stamp_ns
        group.start_one(next(s for s in group.specs if s.name == "planner_node"))
        assert probe.wait_for(lambda: any(lat.stamp_ns > restart_after for lat in probe.latents), STARTUP_S), \
            logs(group)
        with probe.lock:
            new_latent = next(lat for lat in probe.latents if lat.stamp_ns > restart_after)
        assert new_latent.value.seq == 0  # a fresh planner process
        assert probe.wait_for(lambda: acting() and any(
            a.stamp_ns >= new_latent.stamp_ns and np.any(a.value) for a in probe.actions), 30.0), logs(group)
        stale = probe.diag_value("policy", "holds[stale_latent]")
    finally:
        group.stop(grace_s=10.0)
        probe.close()
    assert int(stale) >= 1


def test_demo_runs_episodes_through_ros_and_writes_json_bags_gif(tmp_path, tiny_checkpoint):
    import json

    from PIL import Image

    from lcb_ros.runtime.demo import DemoConfig, run_demo

    camera = list(CAMERA)
    config = DemoConfig(checkpoint=str(tiny_checkpoint), out_dir=str(tmp_path / "demo"),
                        json_path=str(tmp_path / "demo.json"), families=["point_to_block", "separate"],
                        seed=7, max_steps=15, real_time_factor=3.0, timeout_s=400.0,
                        domain_id=pick_domain_id(seed=os.getpid() + 31),
                        params={"sim_bridge_node": camera, "policy_node": camera,
                                "planner_node": camera + ["replan_every:=5"]})
    assert run_demo(config) == 0
    summary = json.loads((tmp_path / "demo.json").read_text())
    assert [e["family"] for e in summary["episodes"]] == ["point_to_block", "separate"]
    for e in summary["episodes"]:
        assert 1 <= e["steps"] <= 15 and isinstance(e["success"], bool)
        info = bags.read_bag_info(e["bag"])
        assert info.episode.family == e["family"] and info.episode.steps == e["steps"]
        assert e["latents"] >= 1 and e["latent_age_s_mean"] is not None
    assert set(summary["rates_hz"]) == {"sim_bridge", "policy", "planner"}
    assert summary["rates_hz"]["sim_bridge"] == pytest.approx(1 / STEP_S, rel=0.1)
    # the GIF shows every other camera frame of the first successful episode (else the first),
    # annotated (`lcb bag render`);
    # how many depends on how fast that episode ended, so the bound comes from its bag
    gif = Image.open(summary["gif"])
    source = next((e for e in summary["episodes"] if e["success"]), summary["episodes"][0])
    camera_frames = sum(1 for _ in bags.iter_messages(source["bag"], ["camera/image_raw"]))
    # the 64x36 camera frame under a banner with the request, the planner's reply and the step
    assert source["family"] in Path(summary["gif"]).name and gif.size[0] == 64 and gif.size[1] > 36
    assert 1 <= gif.n_frames <= -(-camera_frames // 2)   # identical neighbours may merge


def test_demo_without_checkpoint_fails_with_a_clear_message(tmp_path, capsys):
    from lcb_ros.cli import main

    assert main(["demo", "--checkpoint", str(tmp_path / "nope"), "--out", str(tmp_path)]) == 2
    assert "nope" in capsys.readouterr().out


def test_lcb_launch_starts_separate_processes_and_ctrl_c_stops_all(tmp_path, tiny_checkpoint):
    import sys

    env = private_graph_env(pick_domain_id(seed=os.getpid() + 37))
    overrides = [f"policy_node:checkpoint:={tiny_checkpoint / 'policy'}",
                 f"planner_node:checkpoint:={tiny_checkpoint / 'planner'}",
                 "sim_bridge_node:real_time_factor:=2.0", "sim_bridge_node:max_steps:=20"]
    overrides += [f"{exe}:{c}" for exe in ("sim_bridge_node", "policy_node", "planner_node") for c in CAMERA]
    argv = [sys.executable, "-m", "lcb_ros.cli", "launch", "--record", str(tmp_path / "bags"),
            "--log-dir", str(tmp_path / "logs")] + [a for o in overrides for a in ("-p", o)]
    launcher = subprocess.Popen(argv, env={**os.environ, **env, "OMP_NUM_THREADS": "1"},
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    probe = GraphProbe(env)
    try:
        up = probe.wait_for_nodes(["sim_bridge", "policy", "planner", "recorder"], STARTUP_S)
        assert up and launcher.poll() is None
        # lcb.yaml autostarts an episode, possibly before this probe was discovered: start our own
        with probe.lock:
            next_episode = 1 + max([r.value.episode for r in probe.statuses], default=0)
        probe.start_episode("point_to_block", 4)
        assert probe.wait_episode_done(next_episode, timeout=60.0) is not None
        launcher.send_signal(signal.SIGINT)  # what Ctrl-C in a terminal sends
        out, _ = launcher.communicate(timeout=60)
    finally:
        probe.close()
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, out
    # each node's command line holds its own overrides file: none of them may still be running
    marks = [w for line in out.splitlines() if line.startswith("lcb launch: ") and " -m lcb_ros.cli run " in line
             for w in line.split() if w.endswith(".overrides.yaml")]
    assert len(marks) == 4
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert not [m for m in marks if m in ps]
    for name in ("sim_bridge_node", "policy_node", "planner_node", "recorder_node"):
        assert f"{name} stopped (code 0)" in out, out
    names = [b.name for b in bags.find_bags(tmp_path / "bags")]
    assert f"ep_{next_episode:04d}_point_to_block_seed4" in names, names
