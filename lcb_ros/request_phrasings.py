"""Request paraphrases for training (lcb_ros/data/paraphrases_train.json), and the slots they share
with the evaluation's held-out split (lcb_ros/evaluation/paraphrase.py).

Why: the simulator words every request with a handful of verbs ("push", "move", "slide", "put"),
so a planner fitted only on those meets a user's own wording as something new; asked with the
held-out phrasings, LCB solves 0.62 of LT5 episodes against 0.92 templated (docs/results.md,
"Paraphrase split"). These are other wordings, written apart from the held-out ones: no template
is in both files (tests/test_request_phrasings.py). Templates name blocks in full ("the red moon"),
so a paraphrase is never ambiguous, and the low-level goal and its success rule do not change.
"""
from __future__ import annotations

import json
import random
from functools import lru_cache
from pathlib import Path

TRAIN_PARAPHRASE_FILE = Path(__file__).resolve().parent / "data" / "paraphrases_train.json"
DIRECTION_WORDS = {"up": "up", "down": "down", "left": "to the left", "right": "to the right",
                   "up left": "up and to the left", "up right": "up and to the right",
                   "down left": "down and to the left", "down right": "down and to the right"}
NEXT_TO_WORDS = {"up": "above", "down": "below", "left": "to the left", "right": "to the right",
                 "up left": "diagonally up and to the left", "up right": "diagonally up and to the right",
                 "down left": "diagonally down and to the left",
                 "down right": "diagonally down and to the right"}


def read_templates(path: Path) -> dict[str, list[str]]:
    """family -> templates of a paraphrase file (keys starting with "_" are notes)."""
    data = json.loads(Path(path).read_text())
    return {k: v for k, v in data.items() if not k.startswith("_")}


@lru_cache(maxsize=1)
def train_paraphrase_templates() -> dict[str, list[str]]:
    return read_templates(TRAIN_PARAPHRASE_FILE)


def _join(names: list[str]) -> str:
    names = [f"the {n}" for n in names]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def slots(task_info) -> dict[str, str]:
    """The words a template's {slots} are filled with, from the task's goal."""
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


def train_paraphrase_request(task_info, rng: random.Random) -> str:
    """A training paraphrase of this episode's request, chosen by `rng`."""
    templates = train_paraphrase_templates().get(task_info.family)
    if not templates:
        raise ValueError(f"no training paraphrases for family {task_info.family!r}; "
                         f"{TRAIN_PARAPHRASE_FILE.name} has {sorted(train_paraphrase_templates())}")
    return rng.choice(templates).format(**slots(task_info))
