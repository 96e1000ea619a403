"""Does recorder_node keep up? Recorded fraction and recorder CPU at increasing step rates.

One "step" = what sim_bridge_node publishes per control step: a 320x180 rgb8 image (172,800 B),
two poses, a task status and /clock (plus an action, as the policy would). This process publishes
steps at R Hz for D seconds into a recorder_node subprocess (own DDS domain), then stops it with
SIGINT and compares the bag's counts with what was published. R = 10 is real time; `lcb demo`
runs at real_time_factor 4 (40 Hz). Baseline in the same run: writing the same messages straight
into an MCAP bag with rosbags, no ROS (the recorder's upper bound).

    python benchmarks/ros_recorder.py [--rates 10 40 100 200] [--seconds 5]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


def machine() -> dict:
    from lcb_ros.host_info import cpu_model

    load = os.getloadavg()[0]
    return {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version(), "load_avg_1min": load}


def commit() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True).strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def step_messages(t_ns: int, step: int, episode: int = 0):
    from lcb_msgs_py import codecs, status

    rgb = np.full((180, 320, 3), step % 255, np.uint8)
    st = status.TaskStatus(episode=episode, family="block_to_block", seed=0, instruction="push", low_level_instruction="push",
                           stage="regular", step=step, success=False, done=False, clip_count=0)
    return {"camera/image_raw": codecs.image_to_msg(rgb, t_ns), "ee_pose": codecs.pose_to_msg([0.3, 0.0], t_ns),
            "ee_target": codecs.pose_to_msg([0.3, 0.0], t_ns), "task/status": status.status_to_msg(st, t_ns),
            "action": codecs.action_to_msg([0.01, 0.0], t_ns), "/clock": codecs.clock_msg(t_ns)}


def baseline_offline(n_steps: int, out: Path) -> dict:
    """msgs/s writing pre-serialised step messages into an MCAP bag directly."""
    from rclpy.serialization import serialize_message

    from lcb_msgs_py.topics import BY_NAME
    from lcb_ros.bags import EpisodeBagWriter

    steps = [{k: serialize_message(v) for k, v in step_messages(10**9 + i * 10**8, i).items()} for i in range(20)]
    writer = EpisodeBagWriter(out / "offline")
    t0 = time.perf_counter()
    for i in range(n_steps):
        for topic, data in steps[i % 20].items():
            writer.write(topic, BY_NAME[topic].type_name, 10**9 + i * 10**8, data)
    writer.close()
    dt = time.perf_counter() - t0
    n_bytes = sum(len(d) for s in steps for d in s.values()) / 20 * n_steps
    return {"steps_per_s": n_steps / dt, "msgs_per_s": n_steps * 6 / dt, "MB_per_s": n_bytes / dt / 1e6}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def through_ros(rate_hz: float, seconds: float, out: Path, domain: int) -> dict:
    import rclpy

    from lcb_msgs_py import topics
    from lcb_ros import bags
    from lcb_ros.runtime.ros_env import private_graph_env

    env = {**os.environ, **private_graph_env(domain)}
    os.environ.update(private_graph_env(domain))
    bag_dir = out / f"ros_{int(rate_hz)}hz"
    rec = subprocess.Popen([sys.executable, "-m", "lcb_ros.cli", "run", "recorder_node", "--ros-args",
                            "-p", f"out_dir:={bag_dir}"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_publisher", context=ctx)
    pubs = {t: node.create_publisher(topics.BY_NAME[t].msg_class(), t, topics.qos_for(topics.BY_NAME[t]))
            for t in ("camera/image_raw", "ee_pose", "ee_target", "task/status", "action", "/clock")}
    try:
        deadline = time.monotonic() + 60
        while not all(p.get_subscription_count() for p in pubs.values()):
            if time.monotonic() > deadline:
                raise RuntimeError("recorder did not subscribe within 60 s")
            time.sleep(0.1)
        time.sleep(1.0)
        cpu0, n, period = cpu_seconds(rec.pid), int(rate_hz * seconds), 1.0 / rate_hz
        t_start = time.monotonic()
        for i in range(n):
            for topic, msg in step_messages(10**9 + i * 10**8, i).items():
                pubs[topic].publish(msg)
            sleep = t_start + (i + 1) * period - time.monotonic()
            if sleep > 0:
                time.sleep(sleep)
        achieved = n / (time.monotonic() - t_start)
        time.sleep(2.0)  # reorder window + delivery
        cpu = cpu_seconds(rec.pid) - cpu0
    finally:
        rec.send_signal(signal.SIGINT)
        code = rec.wait(30)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    (path,) = bags.find_bags(bag_dir)
    counts = {k: v["count"] for k, v in bags.read_bag_info(path).topics.items()}
    recorded = {t: counts.get(t, 0) / n for t in pubs}
    return {"rate_hz_target": rate_hz, "rate_hz_achieved": achieved, "steps": n, "recorder_exit": code,
            "recorded_fraction": recorded, "min_recorded_fraction": min(recorded.values()),
            "recorder_cpu_s_per_s": cpu / (seconds + 2.0), "recorder_cpu_ms_per_step": cpu / n * 1e3}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rates", type=float, nargs="+", default=[10, 40, 100, 200])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="lcb_bench_recorder_"))
    base = baseline_offline(400, out)
    print(f"offline rosbags MCAP write: {base['steps_per_s']:.0f} steps/s, {base['MB_per_s']:.0f} MB/s")
    rows = []
    for i, rate in enumerate(args.rates):
        r = through_ros(rate, args.seconds, out, domain=150 + (os.getpid() + i) % 50)
        rows.append(r)
        print(f"{rate:>5.0f} Hz target ({r['rate_hz_achieved']:.0f} achieved): min recorded {r['min_recorded_fraction']:.3f}, "
              f"recorder CPU {r['recorder_cpu_s_per_s']:.2f} core, {r['recorder_cpu_ms_per_step']:.2f} ms/step")
    payload = {"benchmark": "ros_recorder", "commit": commit(), "machine": machine(), "seconds": args.seconds,
               "baseline_offline": base, "through_ros": rows,
               "command": " ".join(["python benchmarks/ros_recorder.py", *sys.argv[1:]])}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "ros_recorder.json").write_text(json.dumps(payload, indent=1))
    md = [f"# ros_recorder\n\ncommit `{payload['commit']}` · {payload['machine']['cpu']} × {payload['machine']['cores']}"
          f" · load avg {payload['machine']['load_avg_1min']:.1f} · `{payload['command']}`\n",
          "One step = 320x180 rgb8 image + 2 poses + status + action + /clock (6 messages, ~173 kB).\n",
          f"Baseline (rosbags MCAP writer, no ROS): {base['steps_per_s']:.0f} steps/s, {base['MB_per_s']:.0f} MB/s.\n",
          "| step rate (Hz) | achieved | min recorded fraction | recorder CPU (cores) | CPU ms/step |",
          "|---|---|---|---|---|"]
    md += [f"| {r['rate_hz_target']:.0f} | {r['rate_hz_achieved']:.1f} | {r['min_recorded_fraction']:.3f} | "
           f"{r['recorder_cpu_s_per_s']:.2f} | {r['recorder_cpu_ms_per_step']:.2f} |" for r in rows]
    (RESULTS / "ros_recorder.md").write_text("\n".join(md) + "\n")
    print(f"saved {RESULTS / 'ros_recorder.json'} and .md (bags in {out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
