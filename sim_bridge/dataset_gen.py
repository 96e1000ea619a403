"""Parallel, resumable dataset generation.

Workers are plain subprocesses (`python -m sim_bridge.dataset_gen --worker`) that get their job
list as JSON on stdin and report one JSON line per finished episode on stdout; episodes travel
through the filesystem in the documented format. Nothing is pickled between processes.
"""
from __future__ import annotations

import json
import queue
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from sim_bridge.dataset import episode_dir, write_episode


def _run_jobs(spec: dict, report) -> None:
    """Generate every (family, seed) of spec['jobs']; call report(dict) after each."""
    from sim_bridge.oracle import run_expert_episode
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=spec["num_blocks"], sort_unnamed=spec["sort_unnamed"]))
    for family, seed in spec["jobs"]:
        rec = run_expert_episode(env, family, int(seed), record=True, action_noise=spec["action_noise"],
                                 routes=spec["routes"])
        write_episode(spec["root"], rec, tuple(spec["image_size"]), spec["num_blocks"], spec["action_noise"],
                      spec["routes"])
        report({"family": family, "seed": int(seed), "success": bool(rec.success), "steps": rec.steps})
    env.close()


def _pump(stream, out: queue.Queue) -> None:
    for line in stream:
        if line.startswith("{"):  # other stdout lines (e.g. pybullet's banner) are not reports
            out.put(json.loads(line))
    out.put(None)  # this worker is done


def generate(root, families, episodes: int, seed: int, workers: int = 2,
             image_size: tuple[int, int] = (160, 90), num_blocks: int = 8, progress: bool = True,
             action_noise: float = 0.0, routes: str = "all", sort_unnamed: str = "cheapest") -> dict:
    """Write `episodes` expert episodes per family (seeds seed..seed+episodes-1), skipping
    episodes already on disk. sort_unnamed: PushingEnvConfig's (the corners of an unnamed sort
    request). Returns counts: written, skipped, successes, steps."""
    from tqdm import tqdm

    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes!r}")
    if workers <= 0:
        raise ValueError(f"workers must be positive, got {workers!r}")
    if not (action_noise >= 0.0 and np.isfinite(action_noise)):
        raise ValueError(f"action_noise must be a finite value >= 0, got {action_noise!r}")
    from sim_bridge.experts import ROUTES

    if routes not in ROUTES:
        raise ValueError(f"routes must be one of {ROUTES}, got {routes!r}")
    from sim_bridge.constants import SORT_UNNAMED

    if sort_unnamed not in SORT_UNNAMED:
        raise ValueError(f"sort_unnamed must be one of {SORT_UNNAMED}, got {sort_unnamed!r}")
    root = Path(root)
    for stale in root.glob("*/.tmp_ep_*"):  # left by a killed run; the episode is redone below
        shutil.rmtree(stale, ignore_errors=True)
    jobs, skipped = [], 0
    for family in families:
        for s in range(seed, seed + episodes):
            if episode_dir(root, family, s).exists():
                skipped += 1
            else:
                jobs.append([family, s])
    stats = {"written": 0, "skipped": skipped, "successes": 0, "steps": 0}
    if not jobs:
        return stats
    base = {"root": str(root), "image_size": list(image_size), "num_blocks": num_blocks,
            "action_noise": float(action_noise), "routes": routes, "sort_unnamed": sort_unnamed}
    bar = tqdm(total=len(jobs), desc="episodes", unit="ep", disable=not progress)

    def count(r: dict) -> None:
        stats["written"] += 1
        stats["successes"] += int(r["success"])
        stats["steps"] += r["steps"]
        bar.update(1)

    try:
        if workers == 1:
            _run_jobs({**base, "jobs": jobs}, count)
        else:
            _run_workers(base, jobs, workers, count)
    finally:
        bar.close()
    return stats


def _run_workers(base: dict, jobs: list, workers: int, count) -> None:
    reports: queue.Queue = queue.Queue()
    procs = []
    try:
        for k in range(min(workers, len(jobs))):
            spec = {**base, "jobs": jobs[k::workers]}  # round-robin: families mix across workers
            proc = subprocess.Popen([sys.executable, "-m", "sim_bridge.dataset_gen", "--worker"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            proc.stdin.write(json.dumps(spec))
            proc.stdin.close()
            threading.Thread(target=_pump, args=(proc.stdout, reports), daemon=True).start()
            procs.append(proc)
        running = len(procs)
        while running:
            item = reports.get()
            if item is None:
                running -= 1
            else:
                count(item)
        failed = [p.wait() for p in procs]
        if any(failed):
            raise RuntimeError(f"dataset worker(s) failed with exit codes {failed} (traceback above)")
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait()


def _worker_main() -> int:
    spec = json.loads(sys.stdin.read())

    def report(r: dict) -> None:
        print(json.dumps(r), flush=True)

    _run_jobs(spec, report)
    return 0


if __name__ == "__main__" and "--worker" in sys.argv:
    sys.exit(_worker_main())
