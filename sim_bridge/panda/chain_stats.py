"""Chain arithmetic (CALVIN protocol): success for 1..5 in a row and the average length."""
from __future__ import annotations

from sim_bridge.panda.constants import CHAIN_LENGTH


def completed_length(outcomes) -> int:
    """Subtasks completed in a row from the start of one chain."""
    n = 0
    for ok in outcomes:
        if not ok:
            break
        n += 1
    return n


def chain_summary(chains, length: int = CHAIN_LENGTH) -> dict:
    """{"chains", "success_in_a_row": {"1".."5": rate}, "average_length"} over per-chain outcome lists."""
    if not chains:
        raise ValueError(f"need at least one chain, got {chains!r}")
    lengths = [completed_length(c) for c in chains]
    rows = {str(k): sum(n >= k for n in lengths) / len(lengths) for k in range(1, length + 1)}
    return {"chains": len(lengths), "success_in_a_row": rows, "average_length": sum(lengths) / len(lengths)}
