"""benchmarks/sort_copies.py's step-error counts, which docs/results.md quotes for each sort run."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))

from sort_copies import step_errors  # noqa: E402

CHECKS = "Blue blocks to the top right corner: blue cube: top right corner, blue moon: no corner. Left: blue moon. "


def test_wrong_steps_are_split_into_repeats_and_misread_verdicts():
    plans = [
        {"truth": "push the blue cube to the top right corner.",
         "reply": "Blue blocks to the top right corner: blue cube: no corner, blue moon: no corner. Left: blue cube, "
                  "blue moon. So I will push the blue cube to the top right corner<ACT>"},
        {"truth": "push the blue moon to the top right corner",       # the last step again, against its verdict
         "reply": CHECKS + "So I will push the blue cube to the top right corner<ACT>"},
        {"truth": "push the blue moon to the top right corner",       # the verdict's block, another group's corner
         "reply": CHECKS + "So I will push the blue moon to the bottom left corner<ACT>"},
        {"truth": "push the blue moon to the top right corner", "reply": "Sure, <ACT>."},   # no step stated
    ]
    assert step_errors(plans) == {"wrong": 2, "repeats_previous": 1, "verdict_lists_current": 2,
                                  "verdict_block_other_corner": 1}
