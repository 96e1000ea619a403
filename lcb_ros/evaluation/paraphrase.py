"""The paraphrase split: held-out requests (lcb_ros/data/paraphrases_eval.json) filled from the task.

The low-level goal and its success rule do not change; only the words the planner hears do.
Templates name blocks in full ("the red moon"), so a paraphrase is never ambiguous. The slots are
filled as the training paraphrases' are (lcb_ros/request_phrasings.py); no template is in both.
"""
from __future__ import annotations

import random
from functools import lru_cache
from pathlib import Path

from lcb_ros.request_phrasings import read_templates, slots

PARAPHRASE_FILE = Path(__file__).resolve().parents[1] / "data" / "paraphrases_eval.json"


@lru_cache(maxsize=1)
def paraphrase_templates() -> dict[str, list[str]]:
    return read_templates(PARAPHRASE_FILE)


def paraphrase_request(task_info, seed: int) -> str:
    """A held-out paraphrase of this episode's request, chosen by the episode seed."""
    templates = paraphrase_templates().get(task_info.family)
    if not templates:
        raise ValueError(f"no paraphrase templates for family {task_info.family!r}")
    template = random.Random(seed).choice(templates)
    return template.format(**slots(task_info))
