"""Panda control-step speed with both cameras (issue 6 target: median <= 40 ms on this machine).

    python benchmarks/panda_speed.py [--steps 300] [--tasks open_drawer,lift_red_block,...]

A scripted expert drives the arm (real motion, contacts), and each control step is timed end to
end: IK + 8 physics steps + snapshot + both renders (static 200x200, wrist 84x84). Same run,
same episodes:
- `both_cameras` (headline): the default low-poly render meshes;
- `no_render`: render=False (what oracle and expert runs pay);
- baseline `both_cameras_full_meshes`: pybullet_data's original ~100 k-triangle visual meshes (on the
  first --baseline-tasks tasks only: it is slow).
The first render after each world rebuild is a warm-up and not timed (it loads the meshes).
Also times each camera alone, and the static camera rendered in one pass (baseline for the
composited render the env uses). Saves benchmarks/results/panda_speed.{json,md}.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_common import save  # noqa: E402

DEFAULT_TASKS = "open_drawer,lift_red_block,push_blue_block_left,turn_on_lightbulb,stack_pink_block_on_red_block"


def stats(samples) -> dict:
    ms = np.asarray(samples) * 1e3
    return {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
            "mean_ms": float(ms.mean()), "n": int(ms.size)}


def time_steps(config, tasks, steps_per_task: int) -> tuple[list, list, list, list]:
    """(step wall times, step CPU times, static-render times, wrist-render times) over expert episodes."""
    from sim_bridge.panda.env import PandaEnv
    from sim_bridge.panda.experts import make_expert

    env = PandaEnv(config)
    step_t, cpu_t, static_t, wrist_t = [], [], [], []
    direct_t = []  # one-pass static render: the baseline for the composited one
    for i, task in enumerate(tasks):
        env.reset(seed=i, task=task)
        env.scene.render_static(config.static_size)  # warm-up: the first render after a rebuild loads meshes
        env.scene.render_gripper(config.gripper_size)
        expert = make_expert(task)
        expert.reset(env)
        for _ in range(steps_per_task):
            action = expert.act(env)  # privileged planning, not part of the robot's step
            t0, c0 = time.perf_counter(), time.process_time()
            _, _, done, _ = env.step(action)
            step_t.append(time.perf_counter() - t0)
            cpu_t.append(time.process_time() - c0)
            if config.render:
                t0 = time.perf_counter()
                env.scene.render_static(config.static_size)
                static_t.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                env.scene.render_static_direct(config.static_size)
                direct_t.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                env.scene.render_gripper(config.gripper_size)
                wrist_t.append(time.perf_counter() - t0)
            if done:
                break
    env.close()
    time_steps.direct = direct_t
    return step_t, cpu_t, static_t, wrist_t


def main(argv=None) -> int:
    from sim_bridge.panda.env import PandaEnvConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=60, help="timed steps per task episode")
    ap.add_argument("--tasks", default=DEFAULT_TASKS, help="comma-separated tasks (one episode each)")
    ap.add_argument("--baseline-tasks", type=int, default=2, help="tasks (from the start of --tasks) for the slow full-mesh baseline")
    args = ap.parse_args(argv)
    tasks = args.tasks.split(",")
    runs = {}
    for name, cfg, run_tasks in (("both_cameras", PandaEnvConfig(render=True), tasks),
                                 ("no_render", PandaEnvConfig(render=False), tasks),
                                 ("both_cameras_full_meshes", PandaEnvConfig(render=True, full_meshes=True),
                                  tasks[: args.baseline_tasks])):
        step_t, cpu_t, static_t, wrist_t = time_steps(cfg, run_tasks, args.steps)
        runs[name] = {"step": stats(step_t), "step_cpu": stats(cpu_t)}
        if static_t:
            runs[name]["static_render"] = stats(static_t)
            runs[name]["wrist_render"] = stats(wrist_t)
            runs[name]["static_render_one_pass"] = stats(time_steps.direct)
        print(f"{name:26s} step median {runs[name]['step']['median_ms']:.1f} ms", flush=True)
    target = 40.0
    headline = runs["both_cameras"]["step"]["median_ms"]
    lines = ["| configuration | step median ms (wall) | step p90 ms (wall) | step median ms (CPU) | static render ms "
             "(composited) | static render ms (one pass) | wrist render ms | steps |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in runs.items():
        sr = f"{r['static_render']['median_ms']:.1f}" if "static_render" in r else "-"
        wr = f"{r['wrist_render']['median_ms']:.1f}" if "wrist_render" in r else "-"
        dr = f"{r['static_render_one_pass']['median_ms']:.1f}" if "static_render_one_pass" in r else "-"
        lines.append(f"| {name} | {r['step']['median_ms']:.1f} | {r['step']['p90_ms']:.1f} | "
                     f"{r['step_cpu']['median_ms']:.1f} | {sr} | {dr} | {wr} | {r['step']['n']} |")
    verdict = "meets" if headline <= target else "misses"
    cpu = runs["both_cameras"]["step_cpu"]["median_ms"]
    lines += ["", f"Target: control step with both cameras <= {target:.0f} ms median (wall clock): {verdict} "
              f"({headline:.1f} ms; {cpu:.1f} ms of CPU time per step, which is what an idle core would take).",
              f"Load average during the run (1 min): {os.getloadavg()[0]:.2f} (the CPU is shared)",
              "", "Command: `python benchmarks/panda_speed.py " + " ".join(argv or sys.argv[1:]) + "`"]
    jpath, mpath = save("panda_speed", {"tasks": tasks, "steps_per_task": args.steps, "target_ms": target,
                                        "runs": runs, "load_avg_1min": os.getloadavg()[0]}, "\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {jpath} and {mpath}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
