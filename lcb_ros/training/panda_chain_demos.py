"""Expert demonstrations recorded *inside* CALVIN chains, in the Panda dataset format.

Single-task episodes (`lcb data generate --robot panda`) all start from the home pose with every
block on the table. In a chain, subtask k > 1 starts wherever subtask k-1 left the arm and the
scene (a block held, the drawer open, the hand next to the switch). A policy trained only on the
former meets unseen states at every chain transition, so these episodes add the latter: each
subtask of an expert chain is written as one episode (`family` = its task, `seed` = chain seed ×
10 + position), stopping at the first failure like the evaluation. Chain seeds start at 200 000,
away from the evaluation's (0, 1, ...).

    python -m lcb_ros.training.panda_chain_demos --out /work/data/panda_chains --chains 60
"""
from __future__ import annotations

import argparse
import time

CHAIN_SEED_BASE = 200_000


def record_chain(env, seed: int, action_noise: float = 0.0) -> list:
    """PandaEpisodeRecords of chain `seed`'s subtasks, played by the experts up to the first failure
    (action_noise: DART noise as in oracle.play_expert, seeded by the chain seed)."""
    import numpy as np

    from sim_bridge.panda.chains import sample_chain
    from sim_bridge.panda.oracle import PandaEpisodeRecord, play_expert

    start, tasks = sample_chain(seed)
    obs = env.reset(seed=seed, task=tasks[0], start=start)
    rng = np.random.default_rng(seed) if action_noise > 0 else None
    records = []
    for k, task in enumerate(tasks):
        if k:
            obs = env.begin_task(task)
        rec = PandaEpisodeRecord(task, seed * 10 + k, env.task_info.instruction)
        rec.success, rec.steps, obs = play_expert(env, obs, rec, action_noise, rng)
        records.append(rec)
        if not rec.success:
            break
    return records


def generate_chain_demos(root, chains: int, seed: int = CHAIN_SEED_BASE, static_size: int = 100,
                         gripper_size: int = 84, action_noise: float = 0.0) -> dict:
    """Write the subtasks of `chains` expert chains (seeds seed..) under root; returns counts."""
    from sim_bridge.panda.dataset import episode_dir, write_episode
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig

    if not isinstance(chains, int) or chains < 1:
        raise ValueError(f"chains must be a positive int, got {chains!r}")
    env = PandaEnv(PandaEnvConfig(render=True))
    stats = {"chains": chains, "episodes": 0, "successes": 0, "steps": 0, "skipped_chains": 0}
    try:
        for s in range(seed, seed + chains):
            if episode_dir(root, "_done", s).exists():  # a marker per finished chain: reruns resume
                stats["skipped_chains"] += 1
                continue
            for rec in record_chain(env, s, action_noise):
                write_episode(root, rec, static_size, gripper_size)
                stats["episodes"] += 1
                stats["successes"] += int(rec.success)
                stats["steps"] += rec.steps
            episode_dir(root, "_done", s).mkdir(parents=True)
    finally:
        env.close()
    return stats


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="dataset directory (readable by PandaEpisodeDataset)")
    p.add_argument("--chains", type=int, required=True)
    p.add_argument("--seed", type=int, default=CHAIN_SEED_BASE, help="first chain seed")
    p.add_argument("--static-size", type=int, default=100)
    p.add_argument("--gripper-size", type=int, default=84)
    p.add_argument("--action-noise", type=float, default=0.0,
                   help="std of DART noise on the executed motion inputs (labels stay the expert's)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    stats = generate_chain_demos(args.out, args.chains, args.seed, args.static_size, args.gripper_size,
                                 args.action_noise)
    print(f"{stats} in {time.perf_counter() - t0:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
