"""The paraphrase split: held-out requests (lcb_ros/data/paraphrases_eval.json) filled from the task.

The low-level goal and its success rule do not change; only the words the planner hears do.
Templates name blocks in full ("the red moon"), so a paraphrase is never ambiguous.
"""
from __future__ import annotations

import json
import random
from functools import lru_cache
from pathlib import Path

PARAPHRASE_FILE = Path(__file__).resolve().parents[1] / "data" / "paraphrases_eval.json"
DIRECTION_WORDS = {"up": "up", "down": "down", "left": "to the left", "right": "to the right",
                   "up left": "up and to the left", "up right": "up and to the right",
                   "down left": "down and to the left", "down right": "down and to the right"}
NEXT_TO_WORDS = {"up": "above", "down": "below", "left": "to the left", "right": "to the right",
                 "up left": "diagonally up and to the left", "up right": "diagonally up and to the right",
                 "down left": "diagonally down and to the left",
                 "down right": "diagonally down and to the right"}


@lru_cache(maxsize=1)
def paraphrase_templates() -> dict[str, list[str]]:
    data = json.loads(PARAPHRASE_FILE.read_text())
    return {k: v for k, v in data.items() if not k.startswith("_")}


def _join(names: list[str]) -> str:
    names = [f"the {n}" for n in names]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def slots(task_info) -> dict[str, str]:
    g = task_info.goal
    out = {"block": g.get("block", ""), "target": g.get("target_block", "")}
    if "location" in g:
        out["location"] = g["location"]
    if "direction" in g:
        words = NEXT_TO_WORDS if task_info.family == "block_next_to_block" else DIRECTION_WORDS
        out["direction"] = words[g["direction"]]
    if "avoid" in g:
        out["avoid"] = _join(g["avoid"])
    if "corner" in g:
        out["corner"], out["attribute"] = g["corner"], g.get("attribute", "color")
    if "assignment" in g:
        out["assignment"] = ", ".join(f"the {c} blocks end up in the {corner}"
                                      for c, corner in g["assignment"].items())
    return out


def paraphrase_request(task_info, seed: int) -> str:
    """A held-out paraphrase of this episode's request, chosen by the episode seed."""
    templates = paraphrase_templates().get(task_info.family)
    if not templates:
        raise ValueError(f"no paraphrase templates for family {task_info.family!r}")
    template = random.Random(seed).choice(templates)
    return template.format(**slots(task_info))
