"""`lcb eval`: build each method from its checkpoint, run seeded episodes over worker processes,
aggregate per family with Wilson intervals, write the results JSON.

Workers are separate `python -m lcb_ros.evaluation.worker` processes that exchange JSON files
only (no pickle across processes; `workers.py`). Episode seeds depend on (seed, family, index)
alone and the merged outcomes are sorted, so the results do not depend on the number of workers.
"""
from __future__ import annotations

import os
import time
from dataclasses import asdict
from pathlib import Path

from lcb_ros.evaluation.conditioners import METHODS
from lcb_ros.evaluation.journal import EpisodeJournal
from lcb_ros.evaluation.loop import EpisodeOutcome, EvalConfig, episode_specs, run_episode
from lcb_ros.evaluation.stats import mean_rate, summarise
from lcb_ros.evaluation.workers import ProgressReport, run_workers

DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "default"
# Which sub-directory of a checkpoint each method loads; a missing one is an error, never a fallback.
METHOD_PARTS = {
    "oracle-language": ("policy",),
    "frozen-llm": ("policy",),
    "finetuned-llm": ("policy", "language_planner"),
    "lcb": ("policy", "planner"),
}


def check_checkpoint(method: str, checkpoint: Path) -> None:
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    for part in METHOD_PARTS[method]:
        if not (Path(checkpoint) / part / "config.json").is_file():
            raise FileNotFoundError(f"method {method!r} needs {Path(checkpoint) / part}/config.json "
                                    f"(train it with `lcb train ...`), and does not fall back to another")


def build_conditioner(method: str, checkpoint: Path, encoder, planner_mode: str = "short",
                      oracle_rate: str = "step"):
    """The method's conditioner, loaded from its part of `checkpoint`; planner_mode: the LCB
    planner's reply mode (short | full); oracle_rate: EvalConfig.oracle_rate."""
    from lcb_ros.evaluation import conditioners as M

    check_checkpoint(method, checkpoint)
    if method == "oracle-language":
        return M.OracleLanguage(encoder, every_step=oracle_rate == "step")
    if method == "lcb":
        from lcb_ros.planner import Planner
        return M.LCBConditioner(Planner.from_pretrained(Path(checkpoint) / "planner"), mode=planner_mode)
    if method == "finetuned-llm":
        from lcb_ros.evaluation.text_writers import LanguagePlannerWriter
        return M.TextPlannerConditioner(method, LanguagePlannerWriter.from_pretrained(
            Path(checkpoint) / "language_planner"), encoder)
    from lcb_ros.evaluation.text_writers import FewShotInstructionWriter
    return M.TextPlannerConditioner(method, FewShotInstructionWriter(), encoder)


def check_replan_on_goal(cfg: EvalConfig, policy_config, where: Path) -> None:
    """replan_on_goal with a policy that never says its goal is reached would run the plain
    schedule under another name: refuse it, naming the policy."""
    if cfg.replan_on_goal and not getattr(policy_config, "goal_reached_radius", 0.0):
        raise ValueError(f"replan_on_goal needs a policy with goal_reached_radius > 0 "
                         f"(lcb train configure-policy --set goal_reached_radius=R); {where} has none")


def run_specs(cfg: EvalConfig, method: str, checkpoint: Path, specs, num_threads: int = 0,
              on_outcome=None):
    """Run (family, seed) episodes in this process; returns EpisodeOutcome list in spec order.
    `on_outcome(outcome)` is called as each episode ends."""
    from lcb_ros.evaluation.paraphrase import paraphrase_request
    from lcb_ros.policy.runner import PolicyRunner
    from lcb_ros.text_encoder import TextEncoder
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    if num_threads:
        import torch
        torch.set_num_threads(num_threads)
    encoder = TextEncoder.load()
    conditioner = build_conditioner(method, checkpoint, encoder, cfg.planner_mode, cfg.oracle_rate)
    runner = PolicyRunner.from_pretrained(Path(checkpoint) / "policy", num_threads=num_threads)
    check_replan_on_goal(cfg, runner.policy_config, Path(checkpoint) / "policy")
    env = PushingEnv(PushingEnvConfig(num_blocks=cfg.num_blocks, max_steps=cfg.max_steps))
    outcomes = []
    try:
        for family, seed in specs:
            override = None
            if cfg.instructions == "paraphrase":
                env.reset(seed=seed, family=family)  # the same board the episode will reset to
                override = paraphrase_request(env.task_info, seed)
            outcomes.append(run_episode(env, conditioner, runner, family, seed, cfg, override))
            if on_outcome is not None:
                on_outcome(outcomes[-1])
    finally:
        env.close()
    return outcomes


def _solved(rows) -> str:
    return f"{sum(bool(r['success']) for r in rows)} solved"


def _run_workers(cfg: EvalConfig, method: str, checkpoint: Path, specs, report: ProgressReport,
                 on_outcome=None) -> list[EpisodeOutcome]:
    """`on_outcome(row)` is called with each episode's outcome row as the workers write it."""
    jobs = [{"config": asdict(cfg), "method": method, "checkpoint": str(checkpoint),
             "specs": specs[i::cfg.workers]} for i in range(cfg.workers)]
    rows = run_workers("lcb_ros.evaluation.worker", jobs, f"evaluation for {method!r}:", report, _solved,
                       on_row=on_outcome)
    if len(rows) != len(specs):
        raise RuntimeError(f"the workers for {method!r} returned {len(rows)} of {len(specs)} episodes")
    return [EpisodeOutcome(**r) for r in rows]


def git_commit(here: Path | None = None) -> str:
    """Short HEAD, "+dirty" when the code an episode runs (lcb_ros, lcb_msgs_py, sim_bridge) has
    uncommitted changes; `here` = a directory of the checkout (default: this package's)."""
    from lcb_ros.host_info import git_commit as commit_of

    return commit_of(("lcb_ros", "lcb_msgs_py", "sim_bridge"), here, short=True)


def host() -> str:
    """The CPU the episodes ran on. Its float kernels decide the episodes a closed loop ends on a
    rounding edge (a few in 250 between hosts with and without AVX-512), so a result names it."""
    import torch

    from lcb_ros.host_info import cpu_flags, cpu_model

    flags = cpu_flags()
    isa = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16") if f in flags]
    return f"{cpu_model()}, {os.cpu_count()} cores, {' '.join(isa) or 'no AVX2'}, torch {torch.__version__}"


def evaluate(cfg: EvalConfig, methods, checkpoint: Path = DEFAULT_CHECKPOINT, progress=print,
             journal_at: Path | None = None, resume: bool = False) -> dict:
    """Run every method on the same episodes; returns the results dict (see `lcb eval --help`).
    With `journal_at`, each finished episode is kept there as it ends (`journal.py`); with
    `resume`, the episodes a stopped run kept there are not run again."""
    from sim_bridge import constants as C

    for m in methods:
        check_checkpoint(m, checkpoint)
    specs = episode_specs(cfg)
    commit = git_commit()   # at the start: the code that runs, even if a commit lands mid-run
    journal = None if journal_at is None else EpisodeJournal.open(journal_at, asdict(cfg), checkpoint,
                                                                   commit, resume)
    results: dict = {}
    all_episodes = {}
    for m in methods:
        t0 = time.perf_counter()
        kept = journal.done(m) if journal else {}
        todo = [s for s in specs if tuple(s) not in kept]
        report = ProgressReport(m, len(todo), progress)
        if kept:
            progress(f"{m}: {len(kept)} of {len(specs)} episodes kept from the stopped run, {len(todo)} to run")
        record = (lambda row, m=m: journal.append(m, row)) if journal else None
        if not todo:
            new = []
        elif cfg.workers == 1:
            done: list[dict] = []

            def on_outcome(outcome, done=done, report=report) -> None:
                done.append({"success": outcome.success})
                report.update(len(done), _solved(done))
                if record:
                    record(outcome.to_json())

            new = run_specs(cfg, m, checkpoint, todo, on_outcome=on_outcome)
        else:
            new = _run_workers(cfg, m, checkpoint, todo, report, on_outcome=record)
        wall = max(time.perf_counter() - t0, 1e-6)
        by_spec = {(o.family, o.seed): o for o in new}
        by_spec.update({key: EpisodeOutcome(**row) for key, row in kept.items()})
        outcomes = [by_spec[tuple(s)] for s in specs]
        per_family = summarise([(o.family, o.success, o.steps) for o in outcomes])
        entry = {f: r.to_json() for f, r in per_family.items()}
        entry["mean_lt5"] = mean_rate(per_family, C.LT5)
        # Over the episodes this process ran: a resumed run's earlier wall time is not known.
        sim_seconds = sum(o.steps for o in new) / C.CONTROL_HZ
        entry["throughput"] = {"episodes_per_minute": round(60 * len(new) / wall, 2),
                               "sim_time_over_wall_time": round(sim_seconds / wall, 2),
                               "wall_seconds": round(wall, 1), "episodes_kept_from_a_stopped_run": len(kept)}
        results[m] = entry
        all_episodes[m] = [o.to_json() for o in outcomes]
        progress(f"{m}: " + ", ".join(f"{f} {r.success_rate:.2f}" for f, r in per_family.items())
                 + (f" | mean_lt5 {entry['mean_lt5']:.3f}" if entry["mean_lt5"] is not None else ""))
    results["config"] = asdict(cfg)
    results["commit"] = commit
    results["machine"] = host()
    results["checkpoint"] = str(checkpoint)
    results["episodes"] = all_episodes
    return results
