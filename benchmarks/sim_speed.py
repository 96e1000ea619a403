"""Simulator speed: one control step with rendering at 320x180, and dataset generation throughput.

    nice -n 10 python benchmarks/sim_speed.py [--steps 400] [--episodes 24]

Target (issue 2): median control step (24 physics steps + 320x180 render) <= 15 ms.
Generation throughput is measured with 1 worker (baseline) and 2 workers in the same run.
Saves benchmarks/results/sim_speed.{json,md}.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sim_common import save  # noqa: E402

from sim_bridge.dataset import generate  # noqa: E402
from sim_bridge.experts import make_expert  # noqa: E402
from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig  # noqa: E402


def step_timings(steps: int) -> dict:
    env = PushingEnv(PushingEnvConfig(num_blocks=8, image_width=320, image_height=180))
    step_ms, render_ms, reset_ms, expert_ms = [], [], [], []
    seed, done = 0, True
    expert = None
    while len(step_ms) < steps:
        if done:
            t = time.perf_counter()
            env.reset(seed=seed, family="block_to_block")
            reset_ms.append(1e3 * (time.perf_counter() - t))
            expert = make_expert("block_to_block")
            expert.reset(env)
            seed += 1
        t = time.perf_counter()
        action = expert.act(env)
        expert_ms.append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        _, _, done, _ = env.step(action)
        step_ms.append(1e3 * (time.perf_counter() - t))
        t = time.perf_counter()
        env.scene.render()
        render_ms.append(1e3 * (time.perf_counter() - t))
    env.close()
    q = lambda v: {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "n": len(v)}  # noqa: E731
    return {"step_with_render_ms": q(step_ms), "render_only_ms": q(render_ms),
            "reset_ms": q(reset_ms), "expert_act_ms": q(expert_ms)}


GEN_FAMILIES = ["block_to_block", "block_to_absolute_location"]


def render_baseline(frames: int = 100) -> dict:
    """Baseline for the composited render: the same scene with table and board drawn as geometry
    every frame (what SceneBuilder did before compositing)."""
    env = PushingEnv(PushingEnvConfig(num_blocks=8))
    env.reset(seed=0, family="block_to_block")
    env.scene._make_table(visual=True)  # extra visual bodies in this throwaway env only
    full, composited = [], []
    for _ in range(frames):
        t = time.perf_counter()
        env.scene._render_raw()
        full.append(1e3 * (time.perf_counter() - t))
    env.close()
    env = PushingEnv(PushingEnvConfig(num_blocks=8))
    env.reset(seed=0, family="block_to_block")
    for _ in range(frames):
        t = time.perf_counter()
        env.scene.render()
        composited.append(1e3 * (time.perf_counter() - t))
    env.close()
    return {"full_geometry_render_ms": float(np.median(full)), "composited_render_ms": float(np.median(composited))}


def generation_rate(episodes: int, workers: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        stats = generate(tmp, GEN_FAMILIES, episodes // 2, 1000, workers=workers,
                         image_size=(160, 90), progress=False)
        elapsed = time.perf_counter() - t
    return {"workers": workers, "episodes": stats["written"], "steps": stats["steps"], "seconds": elapsed,
            "steps_per_s": stats["steps"] / elapsed, "episodes_per_s": stats["written"] / elapsed}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--episodes", type=int, default=60)
    args = ap.parse_args()
    timing = step_timings(args.steps)
    baseline = render_baseline()
    gen = [generation_rate(args.episodes, w) for w in (1, 2)]
    s = timing["step_with_render_ms"]
    md = (f"`python benchmarks/sim_speed.py --steps {args.steps} --episodes {args.episodes}`\n\n"
          "| measure | median | p90 |\n|---|---|---|\n" +
          "".join(f"| {k} | {v['median']:.2f} | {v['p90']:.2f} |\n" for k, v in timing.items()) +
          f"\ncontrol step with 320x180 render: median {s['median']:.2f} ms (target <= 15 ms: "
          f"{'met' if s['median'] <= 15 else 'NOT met'})\n\n"
          f"render baseline (same run, same scene): table+board as geometry every frame "
          f"{baseline['full_geometry_render_ms']:.2f} ms vs composited over the pre-rendered background "
          f"{baseline['composited_render_ms']:.2f} ms (median of 100)\n\n"
          f"| dataset generation (160x90, {' + '.join(GEN_FAMILIES)}) | episodes | steps | s | steps/s |\n|---|---|---|---|---|\n" +
          "".join(f"| {g['workers']} worker(s) | {g['episodes']} | {g['steps']} | {g['seconds']:.1f} | {g['steps_per_s']:.0f} |\n" for g in gen) +
          "\n(includes worker start-up: subprocess + imports, ~1-2 s per worker; the machine is shared, "
          f"load average at the end {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(md)
    save("sim_speed", {"timing": timing, "render_baseline": baseline, "generation": gen}, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
