"""`lcb demo`: the whole system, end to end, on the shipped checkpoint.

Starts sim bridge, policy, planner and recorder as separate processes on a private DDS domain in
sim time (faster than real time), runs one episode of each Language-Table family through ROS,
records one bag per episode, then reports per-episode success, node rates and latent ages
measured from the bags in ROS time, writes a GIF of one episode and optionally a JSON summary.
Exit code 0 when every episode ran to its end (success or step limit); episode *success* is a
result, not an error.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "default"
# Stopped first, so their last messages reach the recorder's bags before it stops.
NODES_BEFORE_RECORDER = ("planner_node", "policy_node", "sim_bridge_node")
STARTUP_TIMEOUT_S = 300.0  # first start converts the GGUF LLM (~25 s) on top of torch imports


@dataclass
class DemoConfig:
    """Options of `lcb demo`."""

    # checkpoint dir with policy/ and planner/ (None = lcb_ros/checkpoints/default)
    checkpoint: str | None = None
    # output dir: run_<n>/ with bags/, logs/, params/, the GIF and summary.json
    out_dir: str = "runs/demo"
    # also write the summary JSON here
    json_path: str | None = None
    # families to run, one episode each (None = the five of the paper's Table I)
    families: list[str] | None = None
    # seed of the first episode; the next ones count up
    seed: int = 0
    # episode step limit (None = the sim bridge's default, 200)
    max_steps: int | None = None
    # sim seconds per wall second. 2, not more: the planner's latency counts in sim time, so at
    # factor f a 1 s (wall) plan costs f s of the 4 s re-plan period (measured: benchmarks/ros_demo.md)
    real_time_factor: float = 2.0
    # wall-clock limit of the whole demo, seconds
    timeout_s: float = 900.0
    # ROS_DOMAIN_ID (None = derived from the pid)
    domain_id: int | None = None
    # extra NAME:=VALUE parameters per executable (tests shrink the camera this way)
    params: dict[str, list[str]] = field(default_factory=dict)
    # one seed per episode (None = seed, seed + 1, ...); `lcb eval --ros` passes its own
    seeds: list[int] | None = None
    # synchronous comparison mode (config/lcb_sync.yaml: lockstep sim, policy waits)
    sync: bool = False
    # write a GIF of one episode
    gif: bool = True

    def __post_init__(self):
        from sim_bridge.constants import FAMILIES, LT5

        self.families = list(self.families or LT5)
        bad = [f for f in self.families if f not in FAMILIES]
        if bad:
            raise ValueError(f"unknown families {bad}; valid: {', '.join(FAMILIES)}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed!r}")
        if self.seeds is not None and len(self.seeds) != len(self.families):
            raise ValueError(f"seeds must give one seed per family entry: {len(self.seeds)} seeds for "
                             f"{len(self.families)} episodes")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps!r}")
        if not (math.isfinite(self.real_time_factor) and self.real_time_factor > 0):
            raise ValueError(f"real_time_factor must be > 0, got {self.real_time_factor!r}")
        if not self.timeout_s > 0:
            raise ValueError(f"timeout must be > 0 s, got {self.timeout_s!r}")


def check_checkpoint(path: Path) -> None:
    missing = [str(p) for p in (path / "policy" / "model.safetensors", path / "planner" / "config.json")
               if not p.is_file()]
    if missing:
        raise ValueError(f"checkpoint {str(path)!r} is incomplete: missing {missing}. The shipped default "
                         f"lives in lcb_ros/checkpoints/default; pass --checkpoint DIR (with policy/ and "
                         f"planner/) to use another one")


def new_run_dir(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    n = 1 + max([int(p.name[4:]) for p in root.glob("run_*") if p.name[4:].isdigit()] or [0])
    run = root / f"run_{n:03d}"
    run.mkdir()
    return run


def run_demo(config: DemoConfig) -> int:
    from lcb_ros.runtime.bag_render import render_bag
    from lcb_ros.runtime.demo_report import episode_report, print_summary
    from lcb_ros.runtime.launch import system_specs
    from lcb_ros.runtime.probe import GraphProbe
    from lcb_ros.runtime.processes import ForwardSignals, ProcessGroup
    from lcb_ros.runtime.ros_env import pick_domain_id, private_graph_env

    ckpt = Path(config.checkpoint).expanduser().resolve() if config.checkpoint else DEFAULT_CHECKPOINT
    try:
        check_checkpoint(ckpt)
    except ValueError as exc:
        print(f"lcb demo: {exc}")
        return 2
    run = new_run_dir(Path(config.out_dir).expanduser())
    env = private_graph_env(config.domain_id if config.domain_id is not None else pick_domain_id())
    params = {"sim_bridge_node": ["autostart:=false", f"real_time_factor:={config.real_time_factor}"]
              + ([f"max_steps:={config.max_steps}"] if config.max_steps else []),
              "policy_node": [f"checkpoint:={ckpt / 'policy'}"],
              "planner_node": [f"checkpoint:={ckpt / 'planner'}"]}
    for exe, extra in config.params.items():
        params.setdefault(exe, []).extend(extra)
    specs = system_specs(params=params, sim_time=True, record_dir=run / "bags", overrides_dir=run / "params",
                         env={**env, "HF_HUB_OFFLINE": "1"}, sync=config.sync)
    seeds = config.seeds if config.seeds is not None else [config.seed + i for i in range(len(config.families))]
    group = ProcessGroup(specs, log_dir=run / "logs")
    print(f"lcb demo: {len(config.families)} episodes, checkpoint {ckpt}, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, "
          f"output {run}", flush=True)
    t_start = time.monotonic()
    deadline = t_start + config.timeout_s
    episodes, error = [], None
    probe, startup_s, node_diag = None, None, {}
    with ForwardSignals() as signals:
        try:
            group.start()
            probe = GraphProbe(env)
            nodes = ["sim_bridge", "policy", "planner", "recorder"]
            up = probe.wait_for(lambda: (all(f"lcb_ros/{n}" in probe.diagnostics for n in nodes)
                                         and probe.recorder_hears_status())
                                or signals.requested or len(group.running()) < len(specs),
                                min(STARTUP_TIMEOUT_S, deadline - time.monotonic()))
            if signals.requested:
                error = "interrupted"
            elif not up or len(group.running()) < len(specs):
                error = f"nodes did not come up (running: {group.running()})"
            else:
                startup_s = time.monotonic() - t_start
                print(f"lcb demo: all nodes up after {startup_s:.1f} s", flush=True)
            for i, family in enumerate(config.families if error is None else []):
                t0 = time.monotonic()
                probe.start_episode(family, seeds[i])
                probe.wait_for(lambda: any(r.value.episode == i and r.value.done for r in probe.statuses)
                               or signals.requested or len(group.running()) < len(specs),
                               max(0.0, deadline - time.monotonic()))
                done = [r for r in probe.episode_status(i) if r.value.done]
                if not done:
                    error = ("interrupted" if signals.requested else
                             f"episode {i} ({family}) did not finish (running: {group.running()})")
                    break
                episodes.append({"episode": i, "family": family, "seed": seeds[i],
                                 "success": done[0].value.success, "steps": done[0].value.step,
                                 "wall_s": time.monotonic() - t0})
                print(f"lcb demo: episode {i} {family:<28} success={done[0].value.success!s:<5} "
                      f"steps={done[0].value.step:<4} ({time.monotonic() - t0:.1f} s wall)", flush=True)
        finally:
            if probe is not None:
                with probe.lock:  # the nodes' own last reports (latencies, drop counters)
                    node_diag = {name: dict(e["values"]) for name, e in probe.diagnostics.items()}
                probe.close()
            codes = group.stop_before_recorder(list(NODES_BEFORE_RECORDER))
    if error:
        print(f"lcb demo: FAILED: {error}")
        for name in group.procs:
            print(f"--- last lines of {run / 'logs' / (name + '.log')}:\n{group.log_tail(name, 12)}")
        return 1
    summary = episode_report(run / "bags", episodes)
    summary["wall_s"] = time.monotonic() - t_start
    summary["startup_s"] = startup_s
    summary["run_dir"] = str(run)
    summary["exit_codes"] = codes
    summary["checkpoint"] = str(ckpt)
    summary["node_diagnostics"] = node_diag
    if config.gif:
        gif_source = next((e for e in summary["episodes"] if e["success"]), summary["episodes"][0])
        # every other frame, at the sim's real-time pace
        summary["gif"] = str(render_bag(gif_source["bag"], run / f"demo_{gif_source['family']}.gif", every=2))
    print_summary(summary)
    text = json.dumps(summary, indent=1)
    (run / "summary.json").write_text(text)
    if config.json_path:
        Path(config.json_path).expanduser().parent.mkdir(parents=True, exist_ok=True)
        Path(config.json_path).expanduser().write_text(text)
    return 0
