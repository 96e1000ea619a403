"""Chain sampler: preconditions hold along the chain, categories are distinct, same seed -> same chain."""
import numpy as np
import pytest

from sim_bridge.panda import constants as C
from sim_bridge.panda.chains import (sample_chain, sample_start_for_task, symbolic_of_start, valid_chain)
from sim_bridge.panda.scene import StartState
from sim_bridge.panda.tasks import TASK_NAMES, make_task


def test_same_seed_same_chain_and_start():
    a_start, a_chain = sample_chain(11)
    b_start, b_chain = sample_chain(11)
    assert a_chain == b_chain and a_start == b_start
    others = {tuple(sample_chain(s)[1]) for s in range(12, 20)}
    assert len(others) > 1  # seeds actually matter


def test_chains_are_valid_and_use_distinct_categories():
    for seed in range(30):
        start, chain = sample_chain(seed)
        assert len(chain) == C.CHAIN_LENGTH
        assert len({make_task(t).category for t in chain}) == C.CHAIN_LENGTH
        assert valid_chain(symbolic_of_start(start), chain)


def _start(drawer=0.0, slider=0.0, led=False, light=False):
    return symbolic_of_start(StartState({n: (0.5, 0.0, 0.0) for n in C.BLOCK_NAMES}, drawer, slider, led, light))


def test_preconditions_of_fixture_tasks():
    closed, opened = _start(drawer=0.0), _start(drawer=C.DRAWER_TRAVEL)
    assert make_task("open_drawer").precondition(closed) and not make_task("open_drawer").precondition(opened)
    assert make_task("close_drawer").precondition(opened) and not make_task("close_drawer").precondition(closed)
    assert not make_task("turn_off_led").precondition(_start(led=False))
    assert make_task("turn_on_lightbulb").precondition(_start(light=False))
    assert not make_task("move_slider_left").precondition(_start(slider=C.SLIDER_TRAVEL))


def test_block_preconditions_follow_effects():
    sym = _start(drawer=C.DRAWER_TRAVEL)
    # A drawer holds one block; a placed block cannot be pushed; a covered block cannot be lifted.
    assert valid_chain(sym, ["place_red_block_in_drawer", "close_drawer"])
    assert not valid_chain(sym, ["place_red_block_in_drawer", "push_red_block_left"])
    assert not valid_chain(sym, ["stack_red_block_on_blue_block", "lift_blue_block"])
    assert valid_chain(sym, ["lift_red_block", "stack_red_block_on_blue_block"])
    assert not valid_chain(_start(drawer=0.0), ["place_red_block_in_drawer"])  # drawer closed
    assert not valid_chain(sym, ["open_drawer"])
    assert not valid_chain(sym, ["push_red_block_left", "push_blue_block_right"])  # same category


def test_start_for_task_satisfies_it_and_bad_length_is_rejected():
    rng = np.random.default_rng(0)
    for name in TASK_NAMES:
        assert make_task(name).precondition(symbolic_of_start(sample_start_for_task(rng, name)))
    with pytest.raises(ValueError, match="12"):
        sample_chain(0, length=12)
