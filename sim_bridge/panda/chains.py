"""Start states and 5-task chains (CALVIN long-horizon protocol).

A chain is sampled on the symbolic state: each task's precondition must hold on the state predicted
by the tasks before it, and no category repeats. Same seed -> same start state and same chain.

    start, chain = sample_chain(seed=7)           # StartState, ["open_drawer", "lift_red_block", ...]
"""
from __future__ import annotations

import numpy as np

from sim_bridge.panda import constants as C
from sim_bridge.panda.scene import StartState, sample_block_layout
from sim_bridge.panda.tasks import TASK_NAMES, TASKS, Symbolic, make_task


def sample_start_state(rng: np.random.Generator) -> StartState:
    """Blocks on the table; drawer, door, LED and light each at one end of their range at random."""
    blocks = sample_block_layout(rng)
    drawer, slider, led, light = (bool(v) for v in rng.integers(0, 2, size=4))
    return StartState(blocks, drawer=C.DRAWER_TRAVEL if drawer else 0.0,
                      slider=C.SLIDER_TRAVEL if slider else 0.0, led=led, light=light)


def symbolic_of_start(start: StartState) -> Symbolic:
    return Symbolic(start.drawer > C.DRAWER_TRAVEL / 2, start.slider > C.SLIDER_TRAVEL / 2,
                    bool(start.led), bool(start.light), tuple((n, "table") for n in C.BLOCK_NAMES))


def sample_start_for_task(rng: np.random.Generator, task: str) -> StartState:
    """A start state where `task`'s precondition holds (fixtures are re-drawn until it does)."""
    t = make_task(task)
    for _ in range(200):
        start = sample_start_state(rng)
        if t.precondition(symbolic_of_start(start)):
            return start
    raise RuntimeError(f"no start state satisfies the precondition of {task!r} in 200 draws")


def valid_chain(sym: Symbolic, chain) -> bool:
    """True when every task's precondition holds in turn and no category repeats."""
    seen = set()
    for name in chain:
        task = make_task(name)
        if task.category in seen or not task.precondition(sym):
            return False
        seen.add(task.category)
        sym = task.effect(sym)
    return True


def _extend(rng, sym, chain, seen, length):
    if len(chain) == length:
        return chain
    for idx in rng.permutation(len(TASK_NAMES)):
        task = TASKS[TASK_NAMES[idx]]
        if task.category in seen or not task.precondition(sym):
            continue
        found = _extend(rng, task.effect(sym), chain + [task.name], seen | {task.category}, length)
        if found:
            return found
    return None


def sample_chain(seed: int, length: int = C.CHAIN_LENGTH) -> tuple[StartState, list]:
    """(start state, task names) for chain `seed`; raises ValueError for a bad length."""
    if not isinstance(length, int) or not 1 <= length <= 9:
        raise ValueError(f"chain length must be an int in 1..9 (there are 9 categories), got {length!r}")
    rng = np.random.default_rng([seed, 0xC41])
    for _ in range(100):
        start = sample_start_state(rng)
        chain = _extend(rng, symbolic_of_start(start), [], frozenset(), length)
        if chain:
            return start, chain
    raise RuntimeError(f"no valid chain of length {length} found for seed {seed}")
