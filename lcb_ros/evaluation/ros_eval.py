"""`lcb eval --ros`: the same seeded episodes as in-process, through the three ROS nodes in sim time.

The ROS path differs from in-process only by the runtime: the planner runs asynchronously in its
node with its real latency (in sim time at the chosen real-time factor), messages cross DDS, and
the policy acts on whatever latent has arrived. Only `lcb` runs this way: the planner node is the
LCB planner; the language baselines have no node of their own.
"""
from __future__ import annotations

import json
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from lcb_ros.evaluation.loop import EvalConfig, episode_specs
from lcb_ros.evaluation.stats import mean_rate, summarise

ROS_METHODS = ("lcb",)


def evaluate_ros(cfg: EvalConfig, methods, checkpoint: Path, progress=print,
                 real_time_factor: float = 2.0, out_dir: str = "runs/eval_ros",
                 extra_params: dict[str, list[str]] | None = None, domain_id: int | None = None) -> dict:
    """extra_params: executable -> ['NAME:=VALUE', ...] on top of the shipped YAML files."""
    from lcb_ros.evaluation.evaluate import check_checkpoint, check_replan_on_goal, git_commit, host
    from lcb_ros.runtime.demo import DemoConfig, run_demo
    from sim_bridge import constants as C

    unsupported = [m for m in methods if m not in ROS_METHODS]
    if unsupported:
        raise ValueError(f"--ros runs {', '.join(ROS_METHODS)} only (the planner node is the LCB "
                         f"planner); drop {unsupported} or evaluate them in-process")
    if cfg.instructions != "templated":
        raise ValueError(f"--ros uses the simulator's own instructions; got instructions={cfg.instructions!r}")
    check_checkpoint("lcb", checkpoint)
    if cfg.replan_on_goal:
        from lcb_ros.policy import PolicyConfig
        check_replan_on_goal(cfg, PolicyConfig.load(Path(checkpoint) / "policy"), Path(checkpoint) / "policy")
    specs = episode_specs(cfg)
    params = {"planner_node": [f"replan_every:={cfg.replan_every}", f"mode:={cfg.planner_mode}",
                               f"replan_on_goal:={str(cfg.replan_on_goal).lower()}"]}
    if cfg.sync:
        params["policy_node"] = [f"sync_every:={cfg.replan_every}"]
    for exe, values in (extra_params or {}).items():
        params.setdefault(exe, []).extend(values)
    with tempfile.TemporaryDirectory(prefix="lcb_eval_ros_") as tmp:
        summary_path = Path(tmp) / "summary.json"
        demo = DemoConfig(checkpoint=str(checkpoint), out_dir=out_dir, json_path=str(summary_path),
                          families=[f for f, _ in specs], seeds=[s for _, s in specs],
                          max_steps=cfg.max_steps, real_time_factor=real_time_factor,
                          timeout_s=max(900.0, 60.0 * len(specs)), params=params, sync=cfg.sync, gif=False,
                          domain_id=domain_id)
        t0 = time.perf_counter()
        code = run_demo(demo)
        wall = time.perf_counter() - t0
        if code != 0:
            raise RuntimeError(f"the ROS episodes did not complete (lcb demo machinery exited {code}); "
                               f"node logs are under {out_dir}")
        summary = json.loads(summary_path.read_text())
    rows = summary["episodes"]
    per_family = summarise([(r["family"], r["success"], r["steps"]) for r in rows])
    entry = {f: r.to_json() for f, r in per_family.items()}
    entry["mean_lt5"] = mean_rate(per_family, C.LT5)
    entry["throughput"] = {"episodes_per_minute": round(60 * len(rows) / wall, 2),
                           "sim_time_over_wall_time": round(summary.get("real_time_factor_achieved", 0.0), 2),
                           "wall_seconds": round(wall, 1)}
    entry["ros"] = {"rates_hz": summary.get("rates_hz"), "latent_age_s": summary.get("latent_age_s")}
    progress("lcb (ros): " + ", ".join(f"{f} {r.success_rate:.2f}" for f, r in per_family.items()))
    return {"lcb": entry, "config": {**asdict(cfg), "ros": True, "real_time_factor": real_time_factor},
            "commit": git_commit(), "machine": host(), "checkpoint": str(checkpoint),
            "episodes": {"lcb": [dict({k: r[k] for k in ("family", "seed", "success", "steps", "bag") if k in r},
                                      **({"plans": r["latents"], "goal_events": r["goal_events"]}
                                         if "latents" in r else {}))
                                 for r in rows]}}
