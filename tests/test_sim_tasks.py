"""Task families: success thresholds on hand-placed boards, moving targets, naming, rejection."""
import numpy as np
import pytest

from sim_bridge import constants as C
from sim_bridge.env_types import SceneState
from sim_bridge.tasks import BoardRejected, make_task, referring_names
from sim_bridge.tasks.higher import corner_center

NAMES8 = list(C.BLOCKS_8)


def spread_state(names=NAMES8, effector=(0.45, 0.2)) -> SceneState:
    """Blocks on a grid 0.1 apart, far from each other and from the effector."""
    xs, ys = [0.25, 0.35, 0.45, 0.52], [-0.2, -0.1, 0.0, 0.1]
    cells = [(x, y) for y in ys for x in xs]
    blocks = {n: np.array(cells[i * 2 % len(cells)], float) for i, n in enumerate(names)}
    return SceneState(blocks=blocks, effector_xy=np.array(effector), effector_target_xy=np.array(effector))


def moved(state: SceneState, **updates) -> SceneState:
    blocks = {n: xy.copy() for n, xy in state.blocks.items()}
    for key, xy in updates.items():
        blocks[key.replace("_", " ")] = np.asarray(xy, float)
    return SceneState(blocks=blocks, effector_xy=state.effector_xy.copy(),
                      effector_target_xy=state.effector_target_xy.copy())


def place(state, name, xy) -> SceneState:
    return moved(state, **{name.replace(" ", "_"): xy})


def reset_task(family, seed=0, state=None):
    state = state or spread_state()
    for s in range(seed, seed + 200):
        task = make_task(family, np.random.default_rng(s))
        try:
            task.reset(state)
            return task, state
        except BoardRejected:
            continue
    raise AssertionError("no board accepted")


def test_block_to_block_threshold():
    task, st = reset_task("block_to_block")
    b = st.xy(task.other)
    assert task.reward(place(st, task.block, b + [0.049, 0.0]))[1]
    assert not task.reward(place(st, task.block, b + [0.051, 0.0]))[1]
    assert task.reward(place(st, task.block, b + [0.049, 0.0])) == (1.0, True)


@pytest.mark.parametrize("location", list(C.ABSOLUTE_LOCATIONS))
def test_absolute_location_threshold(location):
    for s in range(500):
        task, st = reset_task("block_to_absolute_location", seed=s)
        if task.location == location:
            break
    spot = np.array(C.ABSOLUTE_LOCATIONS[location])
    r = 0.10 if location == "center" else 0.115
    assert task.reward(place(st, task.block, spot + [0.0, r - 0.001]))[1]
    assert not task.reward(place(st, task.block, spot + [0.0, r + 0.001]))[1]


def test_relative_location_threshold_and_fixed_target():
    task, st = reset_task("block_to_relative_location")
    target = np.array(task.info.goal["target_xy"])
    start = st.xy(task.block)
    assert np.linalg.norm(target - start) == pytest.approx(task.info.goal["magnitude"])
    assert C.SAMPLE_X_MIN <= target[0] <= C.SAMPLE_X_MAX and C.SAMPLE_Y_MIN <= target[1] <= C.SAMPLE_Y_MAX
    assert task.reward(place(st, task.block, target + [0.099, 0]))[1]
    assert not task.reward(place(st, task.block, target + [0.101, 0]))[1]
    other = next(n for n in st.blocks if n != task.block)  # target fixed at reset
    np.testing.assert_array_equal(task.target_xy(place(st, other, [0.3, 0.3])), target)


def test_next_to_threshold_and_moving_target():
    task, st = reset_task("block_next_to_block")
    b = st.xy(task.other)
    off = np.array(task.info.goal["offset"])
    assert task.reward(place(st, task.block, b + off + [0.0, 0.039]))[1]
    assert not task.reward(place(st, task.block, b + 1.1 * off + 0.041 * off / np.linalg.norm(off)))[1]
    assert task.reward(place(st, task.block, b + 0.5 * off))[1]  # any s in 0.5..1.1
    # The target follows B; but B moved 0.05 or more means failure.
    b2 = b + [0.0, 0.049]
    st2 = moved(st, **{task.other.replace(" ", "_"): b2, task.block.replace(" ", "_"): b2 + off})
    assert task.reward(st2)[1]
    np.testing.assert_allclose(task.target_xy(st2) - task.target_xy(st), [0.0, 0.049])
    b3 = b + [0.0, 0.051]
    st3 = moved(st, **{task.other.replace(" ", "_"): b3, task.block.replace(" ", "_"): b3 + off})
    assert not task.reward(st3)[1]


def test_separate_target_moves_with_neighbours_and_threshold():
    st = spread_state()
    a, n1 = NAMES8[0], NAMES8[1]
    st = moved(st, red_moon=[0.30, 0.20], red_pentagon=[0.30, 0.27])  # the only pair of neighbours
    task, st = reset_task("separate", state=st)
    assert task.block in (a, n1) and len(task.avoid) == 1
    target = task.target_xy(st)
    centroid = st.xy(task.avoid[0])
    assert np.linalg.norm(target - centroid) == pytest.approx(0.1)
    # Hand placement: A exactly 0.1 + 0.024 away along the axis -> target stays on that axis.
    away = (st.xy(task.block) - centroid) / np.linalg.norm(st.xy(task.block) - centroid)
    assert task.reward(place(st, task.block, centroid + away * (0.1 + 0.024)))[1]
    assert not task.reward(place(st, task.block, centroid + away * (0.1 + 0.026)))[1]
    assert not task.reward(place(st, task.block, centroid + away * (0.1 - 0.026)))[1]  # too little
    # The target is recomputed from the neighbours' current positions.
    shifted = place(st, task.avoid[0], centroid + [0.05, 0.0])
    assert not np.allclose(task.target_xy(shifted), target)


def test_point_to_block_uses_commanded_target():
    task, st = reset_task("point_to_block")
    b = st.xy(task.block)
    near = SceneState(blocks=st.blocks, effector_xy=np.array([0.2, 0.2]), effector_target_xy=b + [0.049, 0])
    far = SceneState(blocks=st.blocks, effector_xy=b.copy(), effector_target_xy=b + [0.051, 0])
    assert task.reward(near)[1] and not task.reward(far)[1]


def test_reasoning_picks_closest_and_partner():
    st = spread_state()
    st = moved(st, blue_moon=[0.17, 0.28])  # right next to the top right corner
    for s in range(50):
        task, _ = reset_task("reasoning", seed=s, state=st)
        if task.info.goal["corner"] == "top right corner":
            break
    assert task.block == "blue moon"
    attr = task.info.goal["attribute"]
    assert task.other == ("blue cube" if attr == "color" else "red moon")
    assert task.info.low_level_instructions == [f"push the blue moon to the {task.other}"]
    b = st.xy(task.other)
    assert task.reward(place(st, "blue moon", b + [0.049, 0]))[1]
    assert not task.reward(place(st, "blue moon", b + [0.051, 0]))[1]


def sorted_board(assignment):
    blocks = {}
    for n in NAMES8:
        color = n.split()[0]
        centre = corner_center(assignment.get(color, "top left corner"))
        k = [m for m in NAMES8 if m.split()[0] == color].index(n)
        blocks[n] = centre + [0.0, 0.03 if k == 0 else -0.03]
        if color not in assignment:
            blocks[n] = np.array([0.375, 0.0 + 0.05 * k])
    return SceneState(blocks=blocks, effector_xy=np.array([0.4, 0.0]), effector_target_xy=np.array([0.4, 0.0]))


def test_sort_success_rule_subgoals_and_budget():
    for s in range(40):
        task, st = reset_task("sort", seed=s)
        if not task.any_assignment:
            break
    assign = task.assignment
    assert task.info.goal["step_budget"] == C.SORT_STEPS_PER_BLOCK * len(task.order)
    assert len(task.info.low_level_instructions) == len(task.order)
    done = sorted_board(assign)
    assert task.reward(done)[1]
    first = task.order[0]
    corner = corner_center(assign[first.split()[0]])
    assert not task.reward(place(done, first, corner + [C.SORT_SUCCESS + 0.001, 0]))[1]
    assert task.reward(place(done, first, corner + [C.SORT_SUCCESS - 0.001, 0]))[1]
    # Sub-goal index = first block of the order not yet in its corner.
    half = place(done, task.order[1], [0.375, 0.0])
    assert task.subgoal_index(half) == 1
    assert task.subgoals_done(done) == len(task.order) and task.subgoals_done(half) == len(task.order) - 1
    assert task.low_level_instruction(1) == f"push the {task.order[1]} to the {assign[task.order[1].split()[0]]}"


def test_stranded_blocks_are_needed_blocks_beyond_reach():
    # The effector is confined to the board; a block more than 1.5 cm past an edge cannot be pushed back.
    base, _ = reset_task("block_to_block", seed=0)
    state = SceneState({"on board": np.array([0.3, 0.0]), "just over": np.array([C.X_MIN - 0.01, 0.0]),
                        "off the near edge": np.array([C.X_MIN - 0.03, 0.0]),
                        "off the side": np.array([0.4, C.Y_MAX + 0.02])}, np.zeros(2), np.zeros(2))
    assert base.stranded_blocks(state) == ["off the near edge", "off the side"]
    # Sort: a corner region reaches past the edge, so a block beyond reach can still be placed.
    for s in range(40):
        task, _ = reset_task("sort", seed=s)
        if not task.any_assignment:
            break
    done = sorted_board(task.assignment)
    first = task.order[0]
    corner = task.assignment[first.split()[0]]
    edge_x = C.CORNERS[corner][0]
    over_edge_x = edge_x + 0.02 * np.sign(edge_x - C.BOARD_CENTER[0])       # 2 cm past the board's edge
    placed_over_edge = place(done, first, [over_edge_x, corner_center(corner)[1]])
    assert task.reward(placed_over_edge)[1] and task.stranded_blocks(placed_over_edge) == []
    lost = place(done, first, [C.X_MIN - 0.05, 0.0])
    assert not task.reward(lost)[1] and task.stranded_blocks(lost) == [first]


def test_sort_by_color_accepts_any_distinct_corner_assignment():
    for s in range(40):
        task, st = reset_task("sort", seed=s)
        if task.any_assignment:
            break
    colors = ["red", "blue", "green", "yellow"]
    rotated = dict(zip(colors, ["bottom right corner", "top left corner", "top right corner", "bottom left corner"]))
    assert task.reward(sorted_board(rotated))[1]
    same_corner = dict(rotated, blue="bottom right corner")  # two colours share a corner
    assert not task.reward(sorted_board(same_corner))[1]
    # blocks placed count under the map that places most, as success does, not the task's own
    half = place(sorted_board(rotated), "red moon", [0.375, 0.0])
    assert task.subgoals_done(half) == 7 and task.subgoals_done(sorted_board(rotated)) == 8


def test_sort_unnamed_fixed_uses_the_fixed_map_and_keeps_the_rest_of_the_episode():
    """sort_unnamed="fixed" (planner training data): an unnamed request's sub-goals go to
    C.SORT_FIXED_ASSIGNMENT's corners, whatever the board; a named request, the request text, the
    board and the order's grouping are the same as the benchmark's; a bad value is named."""
    unnamed_seen = named_seen = 0
    for s in range(12):
        state = spread_state()
        cheap = make_task("sort", np.random.default_rng(s))
        fixed = make_task("sort", np.random.default_rng(s), sort_unnamed="fixed")
        a, b = cheap.reset(state), fixed.reset(state)
        assert a.instruction == b.instruction
        assert [n.split()[0] for n in cheap.order] == [n.split()[0] for n in fixed.order]
        if fixed.any_assignment:
            unnamed_seen += 1
            assert fixed.assignment == C.SORT_FIXED_ASSIGNMENT
            assert b.goal["unnamed"] == "fixed" and a.goal["unnamed"] == "cheapest"
            assert all(step.endswith(C.SORT_FIXED_ASSIGNMENT[step.split()[2]])
                       for step in b.low_level_instructions)
        else:
            named_seen += 1
            assert a.goal["assignment"] == b.goal["assignment"] and a.low_level_instructions == b.low_level_instructions
    assert unnamed_seen and named_seen
    with pytest.raises(ValueError, match="unnamed must be one of.*'nearest'"):
        make_task("sort", np.random.default_rng(0), sort_unnamed="nearest")


def test_solved_boards_are_rejected_at_reset():
    spot = np.array(C.ABSOLUTE_LOCATIONS["center"])
    solved = SceneState(blocks={n: spot + [0.0, 0.001 * i] for i, n in enumerate(NAMES8)},
                        effector_xy=np.array([0.5, 0.25]), effector_target_xy=np.array([0.5, 0.25]))
    outcomes = set()
    for s in range(60):
        task = make_task("block_to_absolute_location", np.random.default_rng(s))
        try:
            task.reset(solved)
            outcomes.add(("ok", task.location))
        except BoardRejected:
            outcomes.add(("rejected", task.location))
    assert ("rejected", "center") in outcomes
    assert {loc for kind, loc in outcomes if kind == "rejected"} == {"center"}
    assert any(kind == "ok" for kind, _ in outcomes)


def test_naming_uniqueness_rule():
    assert sorted(referring_names("red moon", C.BLOCKS_4)) == sorted(["red moon", "red block", "moon"])
    assert referring_names("red moon", C.BLOCKS_8) == ["red moon"]
    mixed = ["red moon", "red cube", "blue star"]
    assert sorted(referring_names("blue star", mixed)) == sorted(["blue star", "blue block", "star"])
    assert sorted(referring_names("red moon", mixed)) == sorted(["red moon", "moon"])


def test_unknown_family_lists_valid_ones():
    with pytest.raises(ValueError, match="block_to_block.*point_to_block.*sort"):
        make_task("push_it", np.random.default_rng(0))
