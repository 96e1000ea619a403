"""Expert demonstrations recorded *inside* CALVIN chains, in the Panda dataset format.

Single-task episodes (`lcb data generate --robot panda`) all start from the home pose with every
block on the table. In a chain, subtask k > 1 starts wherever subtask k-1 left the arm and the
scene (a block held, the drawer open, the hand next to the switch). A policy trained only on the
former meets unseen states at every chain transition, so these episodes add the latter: each
subtask of an expert chain is written as one episode (`family` = its task, `seed` = chain seed ×
10 + position), stopping at the first failure like the evaluation. Chain seeds start at 200 000,
away from the evaluation's (0, 1, ...).

With `--takeover-from CKPT` (a directory with `policy/`) the chains are a DAgger round with the
expert as labeller through its own recovery: in each subtask the policy acts first (conditioned
on the instruction's embedding, as `oracle-language`) for a random number of steps; if it has not
succeeded by then the expert takes over from wherever the policy left the arm and the scene, and
that recovery is the episode written (the policy's own states are where its data was missing).
A subtask the policy solves is written as nothing and the chain goes on.

    python -m lcb_ros.training.panda_chain_demos --out /work/data/panda_chains --chains 60
    python -m lcb_ros.training.panda_chain_demos --out DIR --chains 100 --takeover-from CKPT
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

CHAIN_SEED_BASE = 200_000
MAX_POLICY_STEPS = 200  # of a subtask's 360: the slowest expert plan (place in drawer) needs ~130


class PolicyFirst:
    """Lets a policy (a runner with `act(obs, latent, age)`) act for up to `max_policy_steps`
    before the expert takes over; `encoder.encode_one` turns the instruction into its latent."""

    def __init__(self, runner, encoder, max_policy_steps: int = 150):
        if not isinstance(max_policy_steps, int) or not 1 <= max_policy_steps <= MAX_POLICY_STEPS:
            raise ValueError(f"max_policy_steps must be an int in 1..{MAX_POLICY_STEPS} (the expert needs the "
                             f"rest of the subtask's 360 steps), got {max_policy_steps!r}")
        self.runner, self.encoder, self.max_policy_steps = runner, encoder, max_policy_steps

    @classmethod
    def from_checkpoint(cls, checkpoint, max_policy_steps: int = 150) -> "PolicyFirst":
        from lcb_ros.policy.panda_runner import load_runner
        from lcb_ros.text_encoder import TextEncoder

        return cls(load_runner(Path(checkpoint) / "policy"), TextEncoder.load(), max_policy_steps)

    def act_until_takeover(self, env, obs, rng) -> tuple[bool, object]:
        """Run the policy for a random 1..max_policy_steps steps: (solved by the policy, last obs)."""
        latent = self.encoder.encode_one(env.task_info.instruction)
        self.runner.reset()
        for _ in range(int(rng.integers(1, self.max_policy_steps + 1))):
            obs, _, done, info = env.step(self.runner.act(obs, latent, 0.0).action)
            if info["success"] or done:
                return bool(info["success"]), obs
        return False, obs


def record_chain(env, seed: int, action_noise: float = 0.0, policy_first: "PolicyFirst | None" = None) -> list:
    """PandaEpisodeRecords of chain `seed`'s subtasks, played by the experts up to the first failure
    (action_noise: DART noise as in oracle.play_expert; policy_first: the policy acts first and only
    the expert's takeovers are recorded, module doc; both seeded by the chain seed)."""
    import numpy as np

    from sim_bridge.panda.chains import sample_chain
    from sim_bridge.panda.oracle import PandaEpisodeRecord, play_expert

    start, tasks = sample_chain(seed)
    obs = env.reset(seed=seed, task=tasks[0], start=start)
    rng = np.random.default_rng(seed) if action_noise > 0 or policy_first is not None else None
    records = []
    for k, task in enumerate(tasks):
        if k:
            obs = env.begin_task(task)
        if policy_first is not None:
            solved, obs = policy_first.act_until_takeover(env, obs, rng)
            if solved:
                continue
        rec = PandaEpisodeRecord(task, seed * 10 + k, env.task_info.instruction)
        rec.success, _, obs = play_expert(env, obs, rec, action_noise, rng)
        rec.steps = len(rec.actions)  # after a takeover the subtask's step counter includes the policy's steps
        records.append(rec)
        if not rec.success:
            break
    return records


def generate_chain_demos(root, chains: int, seed: int = CHAIN_SEED_BASE, static_size: int = 100,
                         gripper_size: int = 84, action_noise: float = 0.0,
                         policy_first: PolicyFirst | None = None) -> dict:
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
            for rec in record_chain(env, s, action_noise, policy_first):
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
    p.add_argument("--takeover-from", default=None,
                   help="checkpoint directory with policy/: the policy acts first, the expert's takeovers are written")
    p.add_argument("--max-policy-steps", type=int, default=150, help="with --takeover-from: most policy steps per subtask")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    policy_first = PolicyFirst.from_checkpoint(args.takeover_from, args.max_policy_steps) if args.takeover_from else None
    stats = generate_chain_demos(args.out, args.chains, args.seed, args.static_size, args.gripper_size,
                                 args.action_noise, policy_first)
    print(f"{stats} in {time.perf_counter() - t0:.0f} s -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
