"""`lcb eval --robot panda --chains N`: the CALVIN long-horizon protocol, in-process.

Each chain is `sim_bridge.panda.chains.sample_chain(seed)`: a start state and 5 tasks of distinct
categories whose preconditions hold in turn. The scene is reset only at the chain start; every
later subtask begins from wherever the previous one left the world (`env.begin_task`); each
subtask gets at most 360 steps; the first failure ends the chain. Reported per method: success for
1..5 in a row and the average length (sim_bridge.panda.chain_stats), plus per-task success.

The methods are the pushing evaluation's conditioners (conditioners.py): `oracle-language` embeds
the current subtask's instruction with the text encoder, `lcb` asks the planner (static camera +
the instruction) for z_ACT at each subtask start and every `replan_every` steps. Two rates as in
loop.py: asynchronous by default (a new latent reaches the policy `planner_delay_steps` later), or
`sync`. Workers are `python -m lcb_ros.evaluation.chains JOB.json OUT.jsonl` processes speaking
JSON (`workers.py`: a line per finished chain, so progress is reported); chain seeds depend on
(seed, index) alone, so results do not depend on the worker count.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace

PANDA_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "panda"  # policy/ (+ planner/)
CHAIN_SEED_STRIDE = 100_000  # chain i of base seed s is s * stride + i
PANDA_METHODS = ("oracle-language", "lcb")


@dataclass
class ChainEvalConfig:
    """What is evaluated and how; every field lands in the results JSON."""

    chains: int = 100  # number of 5-task chains (CALVIN used 1000)
    seed: int = 0  # base seed; chain i uses seed_for(i), the sampler of `lcb sim panda-chains`
    max_steps: int = 360  # step budget of one subtask (the protocol's 360 at most)
    replan_every: int = 40  # LLM update period in environment steps (within a subtask)
    sync: bool = False  # the policy waits for each new latent (True) or acts on the old one (False)
    planner_delay_steps: int = 1  # async: steps between the planner's image and its latent arriving
    workers: int = 1  # worker processes (chains are spread over them; results do not depend on it)
    instructions: str = "templated"  # "templated" (training phrasings) or "paraphrase" (eval-only set)
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        from sim_bridge.panda.constants import MAX_SUBTASK_STEPS

        for name in ("chains", "max_steps", "replan_every", "workers"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}")
        if self.max_steps > MAX_SUBTASK_STEPS:
            raise ValueError(f"max_steps must be <= {MAX_SUBTASK_STEPS} (the protocol's subtask budget), "
                             f"got {self.max_steps!r}")
        if self.seed < 0 or self.planner_delay_steps < 0:
            raise ValueError(f"seed and planner_delay_steps must be >= 0, got {self.seed!r}, "
                             f"{self.planner_delay_steps!r}")
        if self.instructions not in ("templated", "paraphrase"):
            raise ValueError(f"instructions must be 'templated' or 'paraphrase', got {self.instructions!r}")

    def seed_for(self, index: int) -> int:
        return self.seed * CHAIN_SEED_STRIDE + index

    @property
    def split(self) -> str:
        return "eval" if self.instructions == "paraphrase" else "train"


def planner_view(obs):
    """What a conditioner reads: the static camera as `rgb`, and the ground-truth sub-goal."""
    return SimpleNamespace(rgb=obs.rgb_static, low_level_instruction=obs.low_level_instruction,
                           instruction=obs.instruction, step=obs.step)


def run_subtask(env, obs, conditioner, runner, cfg: ChainEvalConfig) -> tuple[dict, object]:
    """Run the env's current subtask to success or the budget: (outcome dict, last observation)."""
    from sim_bridge.panda.constants import CONTROL_HZ

    request = env.task_info.instruction
    conditioner.reset(env.task_info, request, "")
    runner.reset()
    latent, latent_step, pending = None, 0, []  # pending: (ready_step, planned_step, latent)
    held = plans = steps = 0
    texts: list[str] = []
    success = False
    for t in range(cfg.max_steps):
        if conditioner.every_step or t % cfg.replan_every == 0:
            plan = conditioner.plan(planner_view(obs), request)
            plans += 1
            if plan.text and (not texts or texts[-1] != plan.text):
                texts.append(plan.text)
            delay = 0 if (cfg.sync or conditioner.every_step) else cfg.planner_delay_steps
            pending.append((t + delay, t, plan.latent))
        while pending and pending[0][0] <= t:
            _, latent_step, latent = pending.pop(0)
        age = (t - latent_step) / CONTROL_HZ if latent is not None else None
        result = runner.act(obs, latent, age)
        held += int(result.held)
        obs, _, _, info = env.step(result.action)
        steps += 1
        success = bool(info["success"])
        if success:
            break
    return {"task": env.task.name, "instruction": request, "success": success, "steps": steps,
            "held_steps": held, "plans": plans, "planner_texts": texts[:4]}, obs


def run_chain(env, conditioner, runner, seed: int, cfg: ChainEvalConfig) -> dict:
    """One chain: reset once, then each subtask from the state the previous one left; stop at a failure."""
    from sim_bridge.panda.chains import sample_chain

    start, tasks = sample_chain(seed)
    obs = env.reset(seed=seed, task=tasks[0], start=start)
    subtasks = []
    for i, task in enumerate(tasks):
        if i:
            obs = env.begin_task(task)
        outcome, obs = run_subtask(env, obs, conditioner, runner, cfg)
        subtasks.append(outcome)
        if not outcome["success"]:
            break
    return {"seed": seed, "tasks": tasks, "subtasks": subtasks,
            "completed": completed_in_a_row(subtasks)}


def completed_in_a_row(subtasks) -> int:
    n = 0
    for s in subtasks:
        if not s["success"]:
            break
        n += 1
    return n


def summarise_chains(chains: list[dict]) -> dict:
    """success_in_a_row 1..5, average_length, per-task attempts / success_rate (from chain dicts)."""
    from sim_bridge.panda.chain_stats import chain_summary

    summary = chain_summary([[s["success"] for s in c["subtasks"]] for c in chains])
    per_task: dict = {}
    for c in chains:
        for s in c["subtasks"]:
            per_task.setdefault(s["task"], []).append(s["success"])
    summary["per_task"] = {t: {"attempts": len(v), "successes": sum(v), "success_rate": round(sum(v) / len(v), 4)}
                           for t, v in sorted(per_task.items())}
    return summary


def build_panda_method(method: str, checkpoint: Path, encoder, num_threads: int = 0):
    """(conditioner, PandaPolicyRunner) for `method` from `checkpoint/{policy,planner}`."""
    from lcb_ros.evaluation.evaluate import build_conditioner, check_checkpoint
    from lcb_ros.policy.panda_runner import load_runner

    if method not in PANDA_METHODS:
        raise ValueError(f"method {method!r} is not available for the panda; valid: {', '.join(PANDA_METHODS)}")
    check_checkpoint(method, checkpoint)
    runner = load_runner(Path(checkpoint) / "policy", num_threads=num_threads)
    return build_conditioner(method, checkpoint, encoder), runner


def run_seeds(cfg: ChainEvalConfig, method: str, checkpoint: Path, seeds, num_threads: int = 0,
              on_chain=None) -> list[dict]:
    """Run the chains of `seeds` in this process (what a worker does); `on_chain(chain)` is called
    as each chain ends."""
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig

    if num_threads:
        import torch
        torch.set_num_threads(num_threads)
    conditioner, runner = build_panda_method(method, checkpoint, TextEncoder.load(), num_threads)
    env = PandaEnv(PandaEnvConfig(render=True, max_steps=cfg.max_steps, split=cfg.split))
    chains = []
    try:
        for s in seeds:
            chains.append(run_chain(env, conditioner, runner, s, cfg))
            if on_chain is not None:
                on_chain(chains[-1])
    finally:
        env.close()
    return chains


def _run_workers(cfg: ChainEvalConfig, method: str, checkpoint: Path, seeds, progress=print) -> list[dict]:
    from lcb_ros.evaluation.workers import ProgressReport, run_workers

    jobs = [{"config": asdict(cfg), "method": method, "checkpoint": str(checkpoint),
             "seeds": seeds[i::cfg.workers]} for i in range(cfg.workers)]
    rows = run_workers("lcb_ros.evaluation.chains", jobs, f"chain evaluation for {method!r}:",
                       ProgressReport(method, len(seeds), progress, unit="chains"), _tasks_done)
    return sorted(rows, key=lambda r: seeds.index(r["seed"]))


def _tasks_done(chains) -> str:
    return f"{sum(c['completed'] for c in chains)} tasks done in a row"


def evaluate_chains(cfg: ChainEvalConfig, methods, checkpoint: Path, progress=print) -> dict:
    """Every method on the same chains; returns the results dict (written by `lcb eval --robot panda`)."""
    from lcb_ros.evaluation.evaluate import check_checkpoint, git_commit, host
    from sim_bridge.panda.constants import CONTROL_HZ

    for m in methods:
        if m not in PANDA_METHODS:
            raise ValueError(f"method {m!r} is not available for the panda; valid: {', '.join(PANDA_METHODS)}")
        check_checkpoint(m, checkpoint)
    seeds = [cfg.seed_for(i) for i in range(cfg.chains)]
    results: dict = {"robot": "panda", "protocol": "chains"}
    detail = {}
    for m in methods:
        t0 = time.perf_counter()
        chains = (run_seeds(cfg, m, checkpoint, seeds) if cfg.workers == 1
                  else _run_workers(cfg, m, checkpoint, seeds, progress))
        wall = time.perf_counter() - t0
        entry = summarise_chains(chains)
        steps = sum(s["steps"] for c in chains for s in c["subtasks"])
        entry["throughput"] = {"chains_per_minute": round(60 * len(chains) / wall, 2),
                               "sim_time_over_wall_time": round(steps / CONTROL_HZ / wall, 3),
                               "wall_seconds": round(wall, 1)}
        results[m] = entry
        detail[m] = chains
        rows = entry["success_in_a_row"]
        progress(f"{m}: " + " ".join(f"{k}:{v:.2f}" for k, v in rows.items())
                 + f" | average length {entry['average_length']:.2f} ({len(chains)} chains, {wall:.0f} s)")
    results["config"] = asdict(cfg)
    results["commit"] = git_commit()
    results["machine"] = host()
    results["checkpoint"] = str(checkpoint)
    results["chains_detail"] = detail
    return results


def result_entries(results: dict) -> list[str]:
    """Every entry of a chain results dict with an average length, in file order: `lcb eval`'s
    methods, and a benchmark's same-run rows ("scripted-expert", "oracle-language (baseline)")."""
    return [k for k, v in results.items() if isinstance(v, dict) and "average_length" in v]


def markdown(results: dict) -> str:
    """The CALVIN-style table: success for 1..5 in a row and the average length, one row per
    result entry (result_entries)."""
    methods = result_entries(results)
    lines = ["| method | chains | 1 | 2 | 3 | 4 | 5 | avg. len. |", "|---|---|---|---|---|---|---|---|"]
    for m in methods:
        r = results[m]
        rows = " | ".join(f"{r['success_in_a_row'][str(k)]:.2f}" for k in range(1, 6))
        lines.append(f"| {m} | {r['chains']} | {rows} | {r['average_length']:.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    job_path, out_path = (argv or sys.argv[1:])[:2]
    job = json.loads(Path(job_path).read_text())
    cfg = ChainEvalConfig(**job["config"])
    # one core per worker: two workers on two cores beat one worker on two threads
    from lcb_ros.evaluation.workers import line_writer

    with Path(out_path).open("w") as out:
        run_seeds(cfg, job["method"], Path(job["checkpoint"]), job["seeds"], num_threads=1,
                  on_chain=line_writer(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
