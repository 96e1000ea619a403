"""What `lcb demo` reports, measured from the recorded bags (ROS time), not from node self-reports.

Per episode: success and steps (bag metadata), the policy's action rate and the planner's latent
rate over the episode's sim-time span, the policy's goal_reached events, and latent ages: for each action, its observation stamp
minus the planning stamp of the newest latent *of this episode* the recorder had received by then
(actions before the episode's first latent count in `actions_without_latent`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lcb_ros import bags


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def bag_measurements(path) -> dict:
    from lcb_msgs_py.latent import latent_from_msg

    info = bags.read_bag_info(path)
    episode = info.episode.episode_id if info.episode else None
    status_stamps, action_log, action_stamp, latents = [], [], [], []
    goal_events = 0
    for topic, _, log_ns, msg in bags.iter_messages(path, ["task/status", "action", "planner/act_latent",
                                                           "policy/goal_reached"]):
        if topic == "policy/goal_reached":
            goal_events += 1
        elif topic == "task/status":
            status_stamps.append(_stamp(msg))
        elif topic == "action":
            action_log.append(log_ns)
            action_stamp.append(_stamp(msg))
        else:
            lat = latent_from_msg(msg)
            if lat.episode == episode:  # not the previous episode's latent carried into this bag
                latents.append((log_ns, lat.stamp_ns))
    span_s = (max(status_stamps) - min(status_stamps)) * 1e-9 if len(status_stamps) > 1 else 0.0
    ages = []
    for log_ns, stamp in zip(action_log, action_stamp):
        known = [s for t, s in latents if t <= log_ns and s <= stamp]
        if known:
            ages.append((stamp - max(known)) * 1e-9)
    policy_hz = ((len(action_log) - 1) / ((action_log[-1] - action_log[0]) * 1e-9)
                 if len(action_log) > 1 and action_log[-1] > action_log[0] else 0.0)
    return {"sim_s": span_s, "actions": len(action_log), "latents": len(latents), "goal_events": goal_events,
            "policy_hz": policy_hz, "planner_hz": len(latents) / span_s if span_s else 0.0,
            "sim_hz": (len(status_stamps) - 1) / span_s if span_s else 0.0,
            "latent_age_s_mean": float(np.mean(ages)) if ages else None,
            "latent_age_s_max": float(np.max(ages)) if ages else None,
            "actions_without_latent": len(action_log) - len(ages)}


def episode_report(bag_dir, episodes: list[dict]) -> dict:
    """Attach each episode's bag and measurements; overall rates over all episodes."""
    by_id = {}
    for path in bags.find_bags(bag_dir):
        info = bags.read_bag_info(path)
        if info.episode is not None:
            by_id[info.episode.episode_id] = (path, info)
    out = []
    for ep in episodes:
        path, info = by_id.get(ep["episode"], (None, None))
        row = {"family": ep["family"], "success": bool(ep["success"]), "steps": int(ep["steps"]),
               "bag": str(path) if path else None, "seed": ep["seed"], "wall_s": round(ep["wall_s"], 2)}
        if path is not None:
            row.update(bag_measurements(path))
            row["bag_success"] = info.episode.success
        out.append(row)
    sim = sum(r.get("sim_s", 0.0) for r in out)
    wall = sum(r["wall_s"] for r in out)
    ages = [r["latent_age_s_mean"] for r in out if r.get("latent_age_s_mean") is not None]
    rates = {"sim_bridge": sum(r["steps"] for r in out) / sim if sim else 0.0,
             # sim-time-weighted mean of the per-episode action rates (intervals, not counts)
             "policy": sum(r.get("policy_hz", 0.0) * r.get("sim_s", 0.0) for r in out) / sim if sim else 0.0,
             "planner": sum(r.get("latents", 0) for r in out) / sim if sim else 0.0}
    return {"episodes": out, "rates_hz": rates,
            "latent_age_s": {"mean": float(np.mean(ages)) if ages else None,
                             "max": max((r["latent_age_s_max"] for r in out if r.get("latent_age_s_max") is not None),
                                        default=None)},
            "success_rate": sum(r["success"] for r in out) / len(out) if out else 0.0,
            "real_time_factor_achieved": sim / wall if wall else 0.0}


def _fmt(v, digits=2):
    return "-" if v is None else f"{v:.{digits}f}"


def print_summary(summary: dict) -> None:
    print("\n| family | success | steps | policy Hz | planner Hz | latent age mean / max (s) | bag |")
    print("|---|---|---|---|---|---|---|")
    for r in summary["episodes"]:
        print(f"| {r['family']} | {r['success']} | {r['steps']} | {_fmt(r.get('policy_hz'), 1)} | "
              f"{_fmt(r.get('planner_hz'))} | {_fmt(r.get('latent_age_s_mean'))} / {_fmt(r.get('latent_age_s_max'))} | "
              f"{Path(r['bag']).name if r['bag'] else '-'} |")
    rates = summary["rates_hz"]
    print(f"\nrates (ROS time): sim_bridge {rates['sim_bridge']:.2f} Hz, policy {rates['policy']:.2f} Hz, "
          f"planner {rates['planner']:.3f} Hz; success {summary['success_rate']:.0%}; "
          f"real-time factor achieved {summary['real_time_factor_achieved']:.2f}; wall {summary['wall_s']:.1f} s")
    diag = summary.get("node_diagnostics", {})
    plan = diag.get("lcb_ros/planner", {}).get("plan_ms_mean")
    act = diag.get("lcb_ros/policy", {}).get("act_ms_mean")
    if plan or act:
        print(f"node self-reports (last /diagnostics, wall ms): planner plan {plan}, policy act {act}")
    if summary.get("gif"):
        print(f"GIF: {summary['gif']}")
