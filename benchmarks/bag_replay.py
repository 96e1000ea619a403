"""Does a recorded episode, played back with `lcb bag play`, make policy_node act exactly as it did?

The bags of `lcb eval --ros` hold what the policy saw (camera, poses, status, latents, /clock) and
what it did (`action`). This plays each bag, without its actions and goal events, into a live
policy_node (use_sim_time, the given checkpoint) and compares the node's actions with the recorded
ones, stamp by stamp. Identical actions say the runtime is reproducible from a bag: the node's
output is a function of its recorded inputs (same checkpoint, same float kernels). Each rate runs
in the same process one after another: at a higher rate the policy's 10 Hz timer in sim time is
squeezed into less wall time, and a lost best-effort frame changes the history it acts on.
With --keep-order each rate is also replayed in the recorded order: the player waits for the
node's action wherever the bag logged one (`lcb bag play --wait-for action`).

    python benchmarks/bag_replay.py --bags runs/eval_ros/run_003/bags --episodes 10 --rates 1 2 \\
        [--keep-order] [--checkpoint DIR] [--name bag_replay]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from lcb_msgs_py.codecs import stamp_to_ns

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
POLICY_OUTPUTS = ("action", "policy/goal_reached")


def recorded_actions(bag: Path) -> dict[int, tuple[float, float]]:
    from lcb_ros import bags

    return {stamp_to_ns(m.header.stamp): (m.vector.x, m.vector.y)
            for _, _, _, m in bags.iter_messages(bag, ["action"])}


def latent_times(bag: Path) -> list[float]:
    """Sim seconds at which the recorded policy's graph received each latent (the bag's log time)."""
    from lcb_ros import bags

    return [t / 1e9 for _, _, t, _ in bags.iter_messages(bag, ["planner/act_latent"])]


def replay(bag_paths: list[Path], rate: float, checkpoint: str | None, domain: int,
           keep_order: bool = False) -> list[dict]:
    """Play the bags in order into one policy_node subprocess; per bag, how its actions compare.
    keep_order: wait for the node's action wherever the bag logged one (the plan's wait_for)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from lcb_msgs_py import topics
    from lcb_ros.runtime.bag_player import PlaybackPlan, held_topics, make_player

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    params = ["-p", "use_sim_time:=true"] + (["-p", f"checkpoint:={checkpoint}"] if checkpoint else [])
    policy = subprocess.Popen([sys.executable, "-m", "lcb_ros.cli", "run", "policy_node", "--ros-args", *params],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    rclpy.init()
    try:
        held = held_topics(bag_paths)
        inputs = {n: t for n, t in held.items() if n not in POLICY_OUTPUTS}
        played = {**inputs, "action": held["action"]} if keep_order else inputs
        player = make_player(PlaybackPlan(bags=bag_paths, topics=played, rate=rate,
                                          wait_for="action" if keep_order else None))
        acted = {}
        player.create_subscription(topics.ACTION.msg_class(), topics.ACTION.name,
                                   lambda m: acted.__setitem__(stamp_to_ns(m.header.stamp), (m.vector.x, m.vector.y)),
                                   topics.qos_for(topics.ACTION))
        executor = SingleThreadedExecutor()
        executor.add_node(player)
        deadline = time.monotonic() + 120  # the policy node loads its checkpoint and traces
        while not all(p.get_subscription_count() for n, p in player.publishers_by_topic.items()
                      if n in ("camera/image_raw", "planner/act_latent")) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        t0 = time.monotonic()
        player.play(executor.spin_once, delay_s=0.5)
        wall = time.monotonic() - t0
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        rows = []
        for bag in bag_paths:
            rec = recorded_actions(bag)
            same = sorted(k for k in rec if k in acted)
            diffs = [max(abs(rec[k][0] - acted[k][0]), abs(rec[k][1] - acted[k][1])) for k in same]
            first = next((k for k, d in zip(same, diffs) if d != 0.0), None)
            rows.append({"bag": str(bag), "recorded": len(rec), "replayed": len(same),
                         "identical": sum(d == 0.0 for d in diffs), "max_abs_diff_m": max(diffs, default=0.0),
                         "unanswered_s": [k / 1e9 for k in sorted(set(rec) - set(acted))],
                         "first_different_s": None if first is None else first / 1e9,
                         "latents_received_s": latent_times(bag)})
        rows[-1]["wall_s_all_bags"] = round(wall, 2)
        player.destroy_node()
        return rows
    finally:
        rclpy.try_shutdown()
        policy.terminate()
        policy.wait(timeout=30)


def main() -> int:
    from lcb_ros import bags as bag_io
    from lcb_ros.host_info import cpu_model, git_commit

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bags", required=True, help="a directory of episode bags (lcb eval --ros keeps them)")
    ap.add_argument("--episodes", type=int, default=10, help="the first N bags in episode order")
    ap.add_argument("--rates", type=float, nargs="+", default=[1.0, 2.0])
    ap.add_argument("--checkpoint", help="policy checkpoint dir; default the shipped one")
    ap.add_argument("--keep-order", action="store_true",
                    help="also replay each rate waiting for the node's action wherever the bag logged one")
    ap.add_argument("--name", default="bag_replay")
    args = ap.parse_args()
    paths = bag_io.find_bags(args.bags)[:args.episodes]
    if not paths:
        print(f"no bags under {args.bags!r}")
        return 2
    results = {}
    runs = [(rate, keep) for rate in args.rates for keep in ((False, True) if args.keep_order else (False,))]
    for i, (rate, keep) in enumerate(runs):
        rows = replay(paths, rate, args.checkpoint, domain=150 + os.getpid() % 50 + i, keep_order=keep)
        totals = {k: sum(r[k] for r in rows) for k in ("recorded", "replayed", "identical")}
        label = f"{rate:g}" + (", recorded order" if keep else "")
        results[label] = {"episodes": rows, **totals, "max_abs_diff_m": max(r["max_abs_diff_m"] for r in rows),
                          "wall_s": rows[-1]["wall_s_all_bags"]}
        print(f"rate {label}: {totals['identical']} of {totals['recorded']} recorded actions identical "
              f"({totals['replayed']} answered)")
    sha = git_commit(["lcb_ros", "benchmarks/bag_replay.py"], ROOT)
    command = "python benchmarks/bag_replay.py " + " ".join(sys.argv[1:])
    payload = {"benchmark": args.name, "commit": sha, "command": command,
               "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]},
               "checkpoint": args.checkpoint or "lcb_ros/checkpoints/default/policy", "rates": results}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{args.name}.json").write_text(json.dumps(payload, indent=1))
    base = next(iter(results.values()))
    lines = [f"# {args.name}", "", f"`{command}` at commit `{sha}`; {payload['machine']['cpu']} "
             f"({os.cpu_count()} cores, load {payload['machine']['load_avg_1min']:.2f}); policy "
             f"{payload['checkpoint']}; {len(paths)} bags.", "",
             "| rate | recorded actions | answered (same stamp) | identical | max abs diff (m) | wall s | "
             f"identical / rate {next(iter(results))}'s |", "|---|---|---|---|---|---|---|"]
    for rate, r in results.items():
        ratio = r["identical"] / base["identical"] if base["identical"] else float("nan")
        lines.append(f"| {rate} | {r['recorded']} | {r['replayed']} | {r['identical']} | {r['max_abs_diff_m']:.4g} | "
                     f"{r['wall_s']:.1f} | {ratio:.2f} |")
    md = "\n".join(lines) + "\n"
    (RESULTS / f"{args.name}.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
