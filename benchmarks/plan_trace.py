"""Where long-horizon episodes stall, from an `lcb eval` results file's plan traces.

    python benchmarks/plan_trace.py RESULTS.json [--family sort] [--name NAME]

`lcb eval` records, for each plan of an episode, the step it was asked at, how many of the task's
sub-goals held then (sort: blocks in their corners) and the reply it got (EpisodeOutcome.plan_trace).
This splits each method's episodes into windows, plan to next plan (the last ends with the
episode), and counts the windows in which the sub-goals held went up (progress), stayed (stall)
or went down (a placed block knocked out). A stalled window whose reply names the same step as
the window before is the policy not finishing a step it was given twice; one that names another
step is the planner moving on (or back) without progress. With `--oracle-rate replan` in the same
run, oracle-language's windows are what the policy does with the true step at the planner's rate.
For checked sort replies it also compares the blocks the reply says are in their corner with the
count that held. With `--replan-on-goal` runs, plans asked off the period were asked on the
policy's goal event; it counts them and how many came after a window of progress (the step was
done) rather than a stall (the goal head saw its goal while the task's count did not move).
Writes benchmarks/results/NAME.{json,md} (default: the input's name + "_trace").
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_common import save  # noqa: E402

WINDOW_KINDS = ("progress", "stall", "regress")


def said_in(reply: str) -> int | None:
    """Blocks a checked sort reply says are in their group's corner; None for other replies."""
    from lcb_ros.sort_checks import read_checks

    checks = read_checks(reply)
    return sum(said for _, _, group in checks for _, said in group) if checks else None


def episode_windows(episode: dict, replan_every: int = 40) -> list[dict]:
    """One row per plan: its step, the sub-goals held at its start and end, the step its reply
    names, which of WINDOW_KINDS it was, and whether it was asked off the period (on a goal event)."""
    from lcb_ros.chat_data import step_from_reply

    trace, texts = episode["plan_trace"], episode["planner_texts"]
    ends = [row[1] for row in trace[1:]] + [episode["subgoals_done"]]
    rows, previous = [], None
    for (step, held, index), held_after in zip(trace, ends):
        reply = texts[index] if index >= 0 else ""
        named = step_from_reply(reply) if reply else None
        if held_after > held:
            kind = "progress"
        elif held_after < held:
            kind = "regress"
        else:
            kind = "stall"
        rows.append({"step": step, "held": held, "held_after": held_after, "named": named, "kind": kind,
                     "on_goal": step % replan_every != 0,
                     "same_step": named is not None and named == previous,
                     "said_in": said_in(reply) if reply else None})
        previous = named
    return rows


def summarise(episodes: list[dict], replan_every: int = 40) -> dict:
    per_episode = [episode_windows(e, replan_every) for e in episodes]
    windows = [w for rows in per_episode for w in rows]
    counted = [w for w in windows if w["said_in"] is not None]
    out = {"episodes": len(episodes), "solved": sum(bool(e["success"]) for e in episodes),
           "subgoals_done": [e["subgoals_done"] for e in episodes],
           "subgoals": [e["subgoals"] for e in episodes], "windows": len(windows),
           "checked_replies": len(counted),
           "said_in_matches": sum(w["said_in"] == w["held"] for w in counted),
           "said_in_over": sum(w["said_in"] > w["held"] for w in counted)}
    out.update({k: sum(w["kind"] == k for w in windows) for k in WINDOW_KINDS})
    out["stall_same_step"] = sum(w["kind"] == "stall" and w["same_step"] for w in windows)
    # plans asked on a goal event, and whether the window that led to them made progress
    after = [(before, w) for rows in per_episode for before, w in zip(rows, rows[1:]) if w["on_goal"]]
    out["goal_plans"] = len(after)
    out["goal_plans_after_progress"] = sum(before["kind"] == "progress" for before, _ in after)
    out["stall_named"] = sum(w["kind"] == "stall" and w["named"] is not None for w in windows)
    # the step of each episode's last progress: where it stopped moving
    out["last_progress_step"] = [max((w["step"] for w in rows if w["kind"] == "progress"), default=None)
                                 for rows in per_episode]
    return out


def markdown(summary: dict, source: str) -> str:
    lines = [f"From `{source}`. A window runs from one plan to the next; \"held\" counts the sub-goals",
             "holding (sort: blocks in their corners).", "",
             "| method | family | solved | sub-goals held at the end | windows | progress | stall (same step as "
             "before / another step) | regress | checked replies whose count of blocks in = held (over) "
             "| plans on a goal event (after progress) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for method, families in summary.items():
        for family, s in families.items():
            held = ", ".join(f"{d}/{n}" for d, n in zip(s["subgoals_done"], s["subgoals"]))
            checked = (f"{s['said_in_matches']} of {s['checked_replies']} ({s['said_in_over']})"
                       if s["checked_replies"] else "–")
            stall = str(s["stall"]) + (f" ({s['stall_same_step']} / {s['stall_named'] - s['stall_same_step']})"
                                      if s["stall_named"] else "")
            goal = f"{s['goal_plans']} ({s['goal_plans_after_progress']})" if s["goal_plans"] else "–"
            lines.append(f"| {method} | {family} | {s['solved']} of {s['episodes']} | {held} | "
                         f"{s['windows']} | {s['progress']} | {stall} | {s['regress']} | {checked} | {goal} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("results", help="an `lcb eval --json` file")
    ap.add_argument("--family", default=None, help="only this family (default: every traced one)")
    ap.add_argument("--name", default=None)
    args = ap.parse_args()
    results = json.loads(Path(args.results).read_text())
    summary: dict = {}
    replan_every = (results.get("config") or {}).get("replan_every", 40)
    for method, episodes in results.get("episodes", {}).items():
        traced = [e for e in episodes if e.get("plan_trace")]
        for family in sorted({e["family"] for e in traced}):
            if args.family in (None, family):
                summary.setdefault(method, {})[family] = summarise([e for e in traced if e["family"] == family],
                                                                   replan_every)
    if not summary:
        raise SystemExit(f"{args.results} has no traced episodes"
                         + (f" of family {args.family!r}" if args.family else "")
                         + " (traces are recorded since the plan_trace field; an every-step oracle has none)")
    name = args.name or Path(args.results).stem + "_trace"
    md = markdown(summary, args.results)
    save(name, {"source": args.results, "command": "python benchmarks/plan_trace.py " + " ".join(sys.argv[1:]),
                "summary": summary}, md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
