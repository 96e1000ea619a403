"""benchmarks/plan_trace.py's window counts, which docs/results.md quotes for sort evaluations."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from plan_trace import episode_windows, markdown, summarise  # noqa: E402

BLUE = "Blue blocks to the top right corner: blue cube: {cube}, blue moon: {moon}. Left: {left}. "


def _reply(cube: str, moon: str, step: str) -> str:
    left = ", ".join(b for b, c in (("blue cube", cube), ("blue moon", moon)) if c == "no corner") or "none"
    return BLUE.format(cube=cube, moon=moon, left=left) + f"So I will push the {step} to the top right corner<ACT>"


def test_windows_split_progress_stalls_and_knocked_out_blocks():
    texts = [_reply("no corner", "no corner", "blue cube"),          # held 0 -> 1: progress
             _reply("top right corner", "no corner", "blue moon"),   # held 1 -> 1, a new step: stall
             _reply("top right corner", "top right corner", "blue moon")]  # says 2 are in; held 1 -> 0
    episode = {"success": False, "subgoals_done": 0, "subgoals": 2, "planner_texts": texts,
               "plan_trace": [[0, 0, 0], [40, 1, 1], [80, 1, 1], [120, 1, 2]]}
    windows = episode_windows(episode)
    assert [w["kind"] for w in windows] == ["progress", "stall", "stall", "regress"]
    assert [w["same_step"] for w in windows] == [False, False, True, True]
    assert [w["said_in"] for w in windows] == [0, 1, 1, 2]
    s = summarise([episode])
    assert (s["progress"], s["stall"], s["regress"], s["stall_same_step"], s["stall_named"]) == (1, 2, 1, 1, 2)
    assert (s["checked_replies"], s["said_in_matches"], s["said_in_over"]) == (4, 3, 1)
    assert s["last_progress_step"] == [0] and s["subgoals_done"] == [0]


def test_an_oracle_window_has_no_reply_to_read():
    episode = {"success": True, "subgoals_done": 2, "subgoals": 2, "planner_texts": [],
               "plan_trace": [[0, 0, -1], [40, 0, -1], [80, 1, -1]]}
    s = summarise([episode, dict(episode, subgoals=4, subgoals_done=4)])   # a request may name fewer colours
    assert (s["progress"], s["stall"], s["stall_named"], s["checked_replies"]) == (4, 2, 0, 0)
    assert "| 2/2, 4/4 |" in markdown({"oracle": {"sort": s}}, "run.json")



def test_plans_off_the_period_are_counted_as_goal_events_with_what_led_to_them():
    # period 40; plans at 17 (after progress: the step was done) and 63 (after a stall)
    episode = {"success": False, "subgoals_done": 1, "subgoals": 3, "planner_texts": [],
               "plan_trace": [[0, 0, -1], [17, 1, -1], [40, 1, -1], [63, 1, -1], [80, 1, -1]]}
    assert [w["on_goal"] for w in episode_windows(episode, replan_every=40)] == [False, True, False, True, False]
    s = summarise([episode], replan_every=40)
    assert (s["goal_plans"], s["goal_plans_after_progress"]) == (2, 1)
    assert "| 2 (1) |" in markdown({"oracle": {"sort": s}}, "run.json")
    # at period 10, 17 and 63 are still off it; 40 and 80 are not
    assert summarise([episode], replan_every=10)["goal_plans"] == 2
