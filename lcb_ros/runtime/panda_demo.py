"""`lcb demo --robot panda`: CALVIN chains end to end through ROS, one bag per chain.

Starts `sim_bridge_node robot:=panda`, `policy_node robot:=panda` and the recorder (plus the
unchanged `planner_node` for method `lcb`) as separate processes on a private DDS domain in sim
time, runs each chain (`task/start 'chain SEED'`: reset once, subtasks advance on success, the
first failure ends it), and reports per chain how many subtasks succeeded in a row, node rates
measured from the bags, and the CALVIN summary over all chains.

Method `oracle-language` has no planner node: a latent publisher in this process embeds the
current subtask's instruction with the text encoder and publishes it, stamped with each status
(the in-process OracleLanguage re-reads it every step too). `lcb` needs `CHECKPOINT/planner`.
`evaluate_chains_ros` is `lcb eval --robot panda --ros`.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

STARTUP_TIMEOUT_S = 300.0


@dataclass
class PandaDemoConfig:
    """Options of `lcb demo --robot panda`."""

    checkpoint: str | None = None  # dir with policy/ (a panda policy) [+ planner/]; None = lcb_ros/checkpoints/panda
    method: str = "oracle-language"  # "oracle-language" (latent from the instruction) or "lcb" (planner node)
    seeds: list = field(default_factory=lambda: [0])  # one chain per seed (sim_bridge.panda.chains.sample_chain)
    out_dir: str = "runs/panda_demo"  # run_<n>/ with bags/, logs/, params/, summary.json
    json_path: str | None = None  # also write the summary JSON here
    real_time_factor: float = 1.0  # sim seconds per wall second (a step with both cameras ≈ 25 ms)
    subtask_steps: int = 360  # step budget of each subtask (the protocol's 360 at most)
    timeout_s: float = 1800.0  # wall-clock limit of the whole run
    domain_id: int | None = None  # ROS_DOMAIN_ID (None = derived from the pid)
    params: dict = field(default_factory=dict)  # extra NAME:=VALUE per executable

    def __post_init__(self):
        if self.method not in ("oracle-language", "lcb"):
            raise ValueError(f"method must be 'oracle-language' or 'lcb', got {self.method!r}")
        if not self.seeds or any(not isinstance(s, int) or s < 0 for s in self.seeds):
            raise ValueError(f"seeds must be non-negative ints, got {self.seeds!r}")
        if not self.real_time_factor > 0 or not self.timeout_s > 0:
            raise ValueError(f"real_time_factor and timeout_s must be > 0, got {self.real_time_factor!r}, "
                             f"{self.timeout_s!r}")
        if not 0 < self.subtask_steps <= 360:
            raise ValueError(f"subtask_steps must be in 1..360, got {self.subtask_steps!r}")


class OracleLatentPublisher:
    """Publishes TextEncoder(current instruction) on planner/act_latent for every task status."""

    def __init__(self, env: dict[str, str]):
        import os

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from lcb_msgs_py import latent, status, topics
        from lcb_ros.text_encoder import TextEncoder

        os.environ.update(env)
        self.encoder = TextEncoder.load()
        self._rclpy, self._latent, self._status = rclpy, latent, status
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("oracle_latent", context=self.context)
        self.pub = self.node.create_publisher(topics.LATENT.msg_class(), topics.LATENT.name, topics.qos_for(topics.LATENT))
        self.sub = self.node.create_subscription(topics.TASK_STATUS.msg_class(), topics.TASK_STATUS.name,
                                                 self.on_status, topics.qos_for(topics.TASK_STATUS))
        self.seq = 0
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self._executor.spin_once(timeout_sec=0.05)

    def connected(self, latent_subscribers: int = 2) -> bool:
        """Matched with the simulator's status publisher and with the policy's and recorder's latent
        subscriptions: before that, a chain's first latents would reach nobody (discovery takes a
        moment in a fresh process; a short chain can end before it completes)."""
        return self.sub.get_publisher_count() >= 1 and self.pub.get_subscription_count() >= latent_subscribers

    def on_status(self, msg):
        st, stamp = self._status.status_from_msg(msg)
        z = self.encoder.encode_one(st.instruction)
        self.pub.publish(self._latent.latent_to_msg(z, stamp, self._latent.instruction_id(st.instruction),
                                                    st.episode, self.seq))
        self.seq += 1

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def chain_bag_measurements(path) -> dict:
    """From one chain's bag: sim span, actions, latents and their rates, in ROS time."""
    from lcb_ros import bags

    stamps, actions, latents = [], [], 0
    for topic, _, log_ns, msg in bags.iter_messages(path, ["task/status", "arm_action", "planner/act_latent"]):
        if topic == "task/status":
            stamps.append(int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec))
        elif topic == "arm_action":
            actions.append(log_ns)
        else:
            latents += 1
    span = (max(stamps) - min(stamps)) * 1e-9 if len(stamps) > 1 else 0.0
    hz = (len(actions) - 1) / ((actions[-1] - actions[0]) * 1e-9) if len(actions) > 1 and actions[-1] > actions[0] else 0.0
    return {"sim_s": round(span, 2), "statuses": len(stamps), "actions": len(actions), "latents": latents,
            "policy_hz": round(hz, 2), "sim_hz": round((len(stamps) - 1) / span, 2) if span else 0.0}


def _new_run_dir(root: Path) -> Path:
    from lcb_ros.runtime.demo import new_run_dir

    return new_run_dir(root)


def node_params(config: PandaDemoConfig, ckpt: Path) -> tuple[list, dict]:
    """(executables, {executable: ["name:=value", ...]}) of the demo's nodes."""
    from lcb_msgs_py.topics import PANDA_RECORDED
    from sim_bridge.panda.constants import STATIC_SIZE

    params = {"sim_bridge_node": ["robot:=panda", "autostart:=false", f"real_time_factor:={config.real_time_factor}",
                                  f"subtask_steps:={config.subtask_steps}"],
              "policy_node": ["robot:=panda", f"checkpoint:={ckpt / 'policy'}", "rate_hz:=30.0"],
              "recorder_node": [f"topics:={json.dumps([t.name for t in PANDA_RECORDED])}"]}
    exes = ["sim_bridge_node", "policy_node"]
    if config.method == "lcb":
        exes.append("planner_node")
        # the node drops frames of any other size (its defaults are the pushing camera's 320 x 180)
        params["planner_node"] = [f"checkpoint:={ckpt / 'planner'}", f"image_width:={STATIC_SIZE}",
                                  f"image_height:={STATIC_SIZE}"]
    for exe, extra in config.params.items():
        params.setdefault(exe, []).extend(extra)
    return exes, params


def run_panda_demo(config: PandaDemoConfig) -> dict:
    """Run the chains; returns the summary (also written to run_<n>/summary.json). Raises on failure."""
    from lcb_ros.evaluation.chains import PANDA_CHECKPOINT
    from lcb_ros.runtime.demo import NODES_BEFORE_RECORDER
    from lcb_ros.runtime.launch import system_specs
    from lcb_ros.runtime.probe import GraphProbe
    from lcb_ros.runtime.processes import ProcessGroup
    from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env
    from sim_bridge.panda.chains import sample_chain

    ckpt = Path(config.checkpoint).expanduser().resolve() if config.checkpoint else PANDA_CHECKPOINT
    needed = [ckpt / "policy" / "config.json"] + ([ckpt / "planner" / "config.json"] if config.method == "lcb" else [])
    missing = [str(p) for p in needed if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"checkpoint {str(ckpt)!r} lacks {missing} (train the policy with "
                                f"`lcb train panda-policy`)")
    run = _new_run_dir(Path(config.out_dir).expanduser())
    env = private_graph_env(config.domain_id if config.domain_id is not None else pick_domain_id())
    exes, params = node_params(config, ckpt)
    specs = system_specs(executables=exes, params=params, sim_time=True, record_dir=run / "bags",
                         overrides_dir=run / "params", env={**env, "HF_HUB_OFFLINE": "1"})
    group = ProcessGroup(specs, log_dir=run / "logs")
    print(f"lcb demo --robot panda: {len(config.seeds)} chains, method {config.method}, checkpoint {ckpt}, "
          f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, output {run}", flush=True)
    t_start = time.monotonic()
    deadline = t_start + config.timeout_s
    chains, probe, oracle, error = [], None, None, None
    try:
        group.start()
        if config.method == "oracle-language":
            oracle = OracleLatentPublisher(env)
        probe = GraphProbe(env)
        nodes = ["sim_bridge", "policy", "recorder"] + (["planner"] if config.method == "lcb" else [])
        if not probe.wait_for(lambda: (all(f"lcb_ros/{n}" in probe.diagnostics for n in nodes)
                                       and probe.recorder_hears_status()
                                       and (oracle is None or oracle.connected()))
                              or len(group.running()) < len(specs), min(STARTUP_TIMEOUT_S, deadline - time.monotonic())) \
                or len(group.running()) < len(specs):
            unmatched = "; the oracle latent publisher has not matched" if oracle and not oracle.connected() else ""
            raise RuntimeError(f"nodes did not come up (running: {group.running()}{unmatched})")
        startup_s = time.monotonic() - t_start
        for i, seed in enumerate(config.seeds):
            t0 = time.monotonic()
            probe.start_episode("chain", seed)
            final = probe.wait_episode_done(i, max(0.0, deadline - time.monotonic()))
            if final is None:
                raise RuntimeError(f"chain {i} (seed {seed}) did not finish (running: {group.running()})")
            completed = sum(r.value.success for r in probe.episode_status(i))
            _, tasks = sample_chain(seed)
            chains.append({"seed": seed, "tasks": tasks, "completed": completed, "wall_s": round(time.monotonic() - t0, 1),
                           "subtasks": [{"task": t, "success": j < completed} for j, t in
                                        enumerate(tasks[:min(len(tasks), completed + 1)])]})
            print(f"lcb demo --robot panda: chain {i} seed {seed}: {completed}/5 in a row "
                  f"({chains[-1]['wall_s']} s wall)", flush=True)
    except Exception as exc:  # stop the nodes first, then report
        error = exc
    finally:
        for closer in (probe, oracle):
            if closer is not None:
                closer.close()
        codes = group.stop_before_recorder(list(NODES_BEFORE_RECORDER))
    if error is not None:
        tails = "\n".join(f"--- {name}:\n{group.log_tail(name, 8)}" for name in group.procs)
        raise RuntimeError(f"{error}\n{tails}") from error
    from lcb_ros import bags
    from lcb_ros.evaluation.chains import summarise_chains

    found = {}
    for path in bags.find_bags(run / "bags"):
        info = bags.read_bag_info(path)
        if info.episode is not None:
            found[info.episode.episode_id] = path
    for i, c in enumerate(chains):
        if i in found:
            c["bag"] = str(found[i])
            c.update(chain_bag_measurements(found[i]))
    summary = {"robot": "panda", "method": config.method, **summarise_chains(chains), "chains_detail": chains,
               "startup_s": round(startup_s, 1), "wall_s": round(time.monotonic() - t_start, 1),
               "run_dir": str(run), "exit_codes": codes, "checkpoint": str(ckpt), "config": asdict(config)}
    (run / "summary.json").write_text(json.dumps(summary, indent=1))
    if config.json_path:
        Path(config.json_path).expanduser().parent.mkdir(parents=True, exist_ok=True)
        Path(config.json_path).expanduser().write_text(json.dumps(summary, indent=1))
    return summary


def evaluate_chains_ros(cfg, methods, checkpoint: Path, progress=print) -> dict:
    """`lcb eval --robot panda --ros`: the in-process chain seeds, through the ROS nodes."""
    from lcb_ros.evaluation.evaluate import git_commit

    results = {"robot": "panda", "protocol": "chains", "ros": True, "chains_detail": {}}
    for m in methods:
        s = run_panda_demo(PandaDemoConfig(checkpoint=str(checkpoint), method=m, subtask_steps=cfg.max_steps,
                                           seeds=[cfg.seed_for(i) for i in range(cfg.chains)],
                                           out_dir="runs/eval_ros_panda"))
        results[m] = {k: s[k] for k in ("chains", "success_in_a_row", "average_length", "per_task")}
        results[m]["ros"] = {k: s[k] for k in ("run_dir", "wall_s", "startup_s")}
        results["chains_detail"][m] = s["chains_detail"]  # per chain: outcome, bag, rates
        progress(f"{m} (ros): average length {s['average_length']:.2f} over {s['chains']} chains")
    results.update({"config": {**asdict(cfg), "ros": True}, "commit": git_commit(), "checkpoint": str(checkpoint)})
    return results


def main(argv=None) -> int:
    """`lcb demo --robot panda [--chains N] ...` (also: python -m lcb_ros.runtime.panda_demo)."""
    import argparse

    p = argparse.ArgumentParser(prog="lcb demo --robot panda", description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--method", default="oracle-language", choices=("oracle-language", "lcb"))
    p.add_argument("--chains", type=int, default=1)
    p.add_argument("--seed", type=int, default=0, help="first chain seed")
    p.add_argument("--out-dir", default="runs/panda_demo")
    p.add_argument("--json", default=None)
    p.add_argument("--real-time-factor", type=float, default=1.0)
    p.add_argument("--timeout", type=float, default=1800.0)
    args = p.parse_args(argv)
    try:
        summary = run_panda_demo(PandaDemoConfig(
            checkpoint=args.checkpoint, method=args.method, seeds=list(range(args.seed, args.seed + args.chains)),
            out_dir=args.out_dir, json_path=args.json, real_time_factor=args.real_time_factor, timeout_s=args.timeout))
    except (ValueError, FileNotFoundError) as exc:
        print(f"lcb demo --robot panda: {exc}")
        return 2
    except RuntimeError as exc:
        print(f"lcb demo --robot panda: FAILED: {exc}")
        return 1
    print(json.dumps({k: summary[k] for k in ("chains", "success_in_a_row", "average_length", "run_dir")}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
