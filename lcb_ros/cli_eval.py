"""`lcb eval` (run the comparison) and `lcb eval report RESULTS.json` (tables + plots)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _families(text: str) -> tuple[str, ...]:
    from sim_bridge import constants as C

    groups = {"lt5": tuple(C.LT5), "all": tuple(C.FAMILIES)}
    fams: list[str] = []
    for f in (f.strip() for f in text.split(",") if f.strip()):
        if f not in C.FAMILIES and f not in groups:
            raise argparse.ArgumentTypeError(f"unknown family {f!r}; valid: lt5, all, {', '.join(C.FAMILIES)}")
        fams += [g for g in groups.get(f, (f,)) if g not in fams]  # "lt5,reasoning": the five + one
    if not fams:
        raise argparse.ArgumentTypeError(f"no family in {text!r}; valid: lt5, all, {', '.join(C.FAMILIES)}")
    return tuple(fams)


def _methods(text: str) -> tuple[str, ...]:
    from lcb_ros.evaluation.conditioners import METHODS

    if text == "all":
        return METHODS
    methods = tuple(m.strip() for m in text.split(",") if m.strip())
    for m in methods:
        if m not in METHODS:
            raise argparse.ArgumentTypeError(f"unknown method {m!r}; valid: all, {', '.join(METHODS)}")
    return methods


def cmd_eval_panda(args) -> int:
    """`lcb eval --robot panda --chains N`: the CALVIN long-horizon protocol (evaluation/chains.py)."""
    from lcb_ros.evaluation.chains import PANDA_CHECKPOINT, ChainEvalConfig, evaluate_chains, markdown

    if args.ros:
        from lcb_ros.runtime.panda_demo import evaluate_chains_ros as runner
    else:
        runner = evaluate_chains
    methods = tuple(m for m in args.methods if m != "all")
    if args.planner_mode != "short":
        raise SystemExit(f"--planner-mode {args.planner_mode} is for the pushing evaluation; the panda chains "
                         f"plan in short mode")
    cfg = ChainEvalConfig(chains=args.chains or 100, seed=args.seed, max_steps=args.max_steps or 360,
                          replan_every=args.replan_every, sync=args.sync,
                          planner_delay_steps=args.planner_delay_steps, workers=args.workers,
                          instructions=args.instructions)
    try:
        results = runner(cfg, methods, Path(args.checkpoint or PANDA_CHECKPOINT))
    except (ValueError, FileNotFoundError) as exc:  # a missing checkpoint part or a wrong method
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results["command"] = "lcb eval " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["eval"] else None
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f"wrote {args.json}")
    print(markdown(results))
    return 0


def _stop_cleanly_on_sigterm(journal: Path) -> None:
    """A closed session or `kill` sends SIGTERM, which would end the process before the workers'
    last rows reach the journal; as an exception it unwinds like Ctrl-C does."""
    import signal

    def stop(signum, frame):
        raise SystemExit(f"lcb eval stopped by signal {signum}; the finished episodes are kept in {journal} "
                         f"(the same command with --resume goes on from there)")
    signal.signal(signal.SIGTERM, stop)


def cmd_eval(args) -> int:
    from lcb_ros.evaluation.evaluate import DEFAULT_CHECKPOINT, evaluate
    from lcb_ros.evaluation.loop import EvalConfig

    if args.robot == "panda":
        return cmd_eval_panda(args)
    if args.chains:
        raise SystemExit(f"--chains {args.chains} needs --robot panda (the pushing benchmark has no chains)")
    if args.resume and not args.json:
        raise SystemExit("--resume continues the run whose episodes were kept beside its --json PATH: give --json")
    if args.resume and args.ros:
        raise SystemExit("--resume is for in-process runs; --ros runs keep each episode's bag instead")
    cfg = EvalConfig(families=args.families, episodes=args.episodes, seed=args.seed,
                     num_blocks=args.blocks, max_steps=args.max_steps or 200, replan_every=args.replan_every,
                     sync=args.sync, planner_delay_steps=args.planner_delay_steps, workers=args.workers,
                     instructions=args.instructions, planner_mode=args.planner_mode,
                     oracle_rate=args.oracle_rate, replan_on_goal=args.replan_on_goal)
    checkpoint = Path(args.checkpoint or DEFAULT_CHECKPOINT)
    journal = None
    if args.ros:
        from lcb_ros.evaluation.ros_eval import evaluate_ros
        results = evaluate_ros(cfg, args.methods, checkpoint)
    else:
        from lcb_ros.evaluation.journal import journal_path
        journal = journal_path(Path(args.json)) if args.json else None
        if journal is not None:
            _stop_cleanly_on_sigterm(journal)
        results = evaluate(cfg, args.methods, checkpoint, journal_at=journal, resume=args.resume)
    results["command"] = "lcb eval " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["eval"] else None
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1))
        print(f"wrote {args.json}")
        if journal is not None:
            journal.unlink(missing_ok=True)   # the results JSON now holds every episode it kept
    from lcb_ros.evaluation.report import markdown
    print(markdown(results))
    return 0


def cmd_report(args) -> int:
    from lcb_ros.evaluation.report import write_report

    against = Path(args.against) if args.against else None
    chat = [Path(c) for c in args.chat or ()]
    if args.against_method and against is None:
        print("lcb eval report: --against-method needs --against", file=sys.stderr)
        return 2
    try:
        paths = write_report(Path(args.results), Path(args.out) if args.out else None, against, chat,
                             against_method=args.against_method)
    except ValueError as exc:
        print(f"lcb eval report: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path}")
    return 0


def register(top, groups) -> None:
    from lcb_ros.evaluation.evaluate import DEFAULT_CHECKPOINT

    p = top.add_parser("eval", help="evaluate methods in the simulator (in-process, or --ros)",
                       description="Run seeded episodes per family and method; `lcb eval report` draws them.")
    p.add_argument("--families", default="lt5", type=_families, help="lt5 (the paper's Table I), all, or a comma list")
    p.add_argument("--methods", default="oracle-language,lcb", type=_methods,
                   help="all, or a comma list of oracle-language, frozen-llm, finetuned-llm, lcb")
    p.add_argument("--episodes", type=int, default=50, help="episodes per family (default 50)")
    p.add_argument("--seed", type=int, default=0, help="base seed (episodes never overlap training seeds)")
    p.add_argument("--blocks", type=int, default=8, choices=(4, 8))
    p.add_argument("--robot", choices=("pushing", "panda"), default="pushing",
                   help="pushing: Language-Table families; panda: CALVIN-style 5-task chains")
    p.add_argument("--chains", type=int, default=0, help="panda: number of 5-task chains (default 100)")
    p.add_argument("--max-steps", type=int, default=None,
                   help="steps per episode (pushing: 200; sort uses its budget) or per subtask (panda: 360)")
    p.add_argument("--replan-every", type=int, default=40, help="LLM update period in env steps")
    p.add_argument("--sync", action="store_true", help="the policy waits for each new latent")
    p.add_argument("--planner-delay-steps", type=int, default=1,
                   help="async in-process: steps before a new latent reaches the policy")
    p.add_argument("--workers", type=int, default=2, help="worker processes (results do not depend on it)")
    p.add_argument("--instructions", choices=("templated", "paraphrase"), default="templated")
    p.add_argument("--planner-mode", choices=("short", "full"), default="short",
                   help="lcb: the planner's reply; full = it says the step it will take before <ACT>")
    p.add_argument("--oracle-rate", choices=("step", "replan"), default="step",
                   help="oracle-language: read the true sub-goal every step (the paper's LangTable) or every "
                        "--replan-every steps with the planner's delay (a perfect planner's ceiling)")
    p.add_argument("--replan-on-goal", action="store_true",
                   help="also ask the planner when the policy's goal head first sees its block at the goal "
                        "(needs a policy with goal_reached_radius; lcb train configure-policy sets it)")
    p.add_argument("--ros", action="store_true",
                   help="run the episodes through the three ROS nodes in sim time (method lcb)")
    p.add_argument("--checkpoint", default=None, help=f"checkpoint directory with policy/ (and planner/); "
                   f"default {DEFAULT_CHECKPOINT} (pushing) or lcb_ros/checkpoints/panda (panda)")
    p.add_argument("--json", help="write the results JSON here; until it is written, each finished episode "
                   "is kept in JSON.episodes.jsonl beside it")
    p.add_argument("--resume", action="store_true",
                   help="continue a stopped run with the same --json and settings: the episodes kept in "
                        "JSON.episodes.jsonl are not run again")
    p.set_defaults(func=cmd_eval)
    sub = p.add_subparsers(dest="subcommand", metavar="SUBCOMMAND")
    r = sub.add_parser("report", help="markdown table (paper's Table I layout; for panda chains the CALVIN "
                       "table) + bar plot from a results JSON")
    r.add_argument("results")
    r.add_argument("--out", help="output directory (default: next to the results)")
    r.add_argument("--against", help="another results JSON (e.g. templated vs paraphrase, in-process vs "
                   "--ros, two panda checkpoints on the same chains): adds a comparison table")
    r.add_argument("--against-method", metavar="METHOD",
                   help="compare every method of RESULTS with this one method of --against (e.g. lcb "
                   "against an oracle-language run on the same seeds); default: the same method in both")
    r.add_argument("--chat", nargs="+", metavar="ACT_RELIABILITY_JSON",
                   help="results of benchmarks/act_reliability.py: adds the <ACT>-reliability and "
                   "chat-retention table (e.g. the shipped planner, and with and without replay)")
    r.set_defaults(func=cmd_report)
