"""Checked sort replies (PlannerConfig.sort_checks): on the expert's own sort episode every reply
names the step the expert was executing, its checks say what the scene text's "In corners:"
clause says, the longest reply fits the decoding budget, and bad configs are refused."""
from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from lcb_ros import chat_data as cd
from lcb_ros.sort_checks import checked_sort_reply, read_checks, read_left

GOAL = {"assignment": {"red": "top left corner", "blue": "bottom right corner"},
        "order": ["red moon", "red pentagon", "blue moon", "blue cube"]}


def _board(placed: dict) -> dict:
    """The four blocks of GOAL, each at its corner centre when placed[name], else mid-table."""
    from sim_bridge.tasks.higher import corner_center

    corner = {"red": "top left corner", "blue": "bottom right corner"}
    return {n: corner_center(corner[n.split()[0]]) if placed.get(n) else np.array([0.4, 0.0])
            for n in ("red moon", "red pentagon", "blue moon", "blue cube")}


def test_the_reply_walks_the_groups_in_order_and_stops_at_the_first_unfinished():
    board = _board({"red moon": True, "red pentagon": True, "blue moon": True})
    step = "push the blue cube to the bottom right corner"
    assert checked_sort_reply(GOAL, board, step) == (
        "Red blocks to the top left corner: red moon in, red pentagon in. Blue blocks to the bottom "
        "right corner: blue moon in, blue cube not in. So I will push the blue cube to the bottom right corner <ACT>.")
    assert cd.step_from_reply(checked_sort_reply(GOAL, board, step)) == step
    # either unplaced block of the first unfinished group is a step; a later group's is not
    board = _board({})
    assert checked_sort_reply(GOAL, board, "push the red pentagon to the top left corner").startswith(
        "Red blocks to the top left corner: red moon not in, red pentagon not in. So I will push the red pentagon")
    assert checked_sort_reply(GOAL, board, "push the blue cube to the bottom right corner") is None
    # a step already done, and a finished board, get the plain answer (None)
    assert checked_sort_reply(GOAL, _board({"red moon": True}), "push the red moon to the top left corner") is None
    assert checked_sort_reply(GOAL, _board(dict.fromkeys(GOAL["order"], True)),
                              "push the blue cube to the bottom right corner") is None
    with pytest.raises(ValueError, match="assigns no corner to \\['blue'\\]"):
        checked_sort_reply({"assignment": {"red": "top left corner"}, "order": GOAL["order"]}, board, "push x")


def test_the_copy_form_copies_each_blocks_scene_clause_and_reads_back():
    from lcb_ros.planner.object_tokens import block_corners_text

    board = _board({"red moon": True, "red pentagon": True, "blue moon": True})
    step = "push the blue cube to the bottom right corner"
    reply = checked_sort_reply(GOAL, board, step, form="copy")
    assert reply == ("Red blocks to the top left corner: red moon: top left corner, red pentagon: top left corner. "
                     "Blue blocks to the bottom right corner: blue moon: bottom right corner, blue cube: no corner. "
                     "So I will push the blue cube to the bottom right corner <ACT>.")
    for name, clause in (c.split(": ") for c in block_corners_text(board).split("; ")):
        assert f"{name}: {clause}" in reply          # each check is the scene text's clause verbatim
    assert cd.step_from_reply(reply) == step
    verdicts = checked_sort_reply(GOAL, board, step)
    assert read_checks(reply) == read_checks(verdicts) == [
        ("red", "top left corner", [("red moon", True), ("red pentagon", True)]),
        ("blue", "bottom right corner", [("blue moon", True), ("blue cube", False)])]
    # a block in another group's corner is copied as that corner, and read as not in
    from sim_bridge.tasks.higher import corner_center
    board["red moon"] = corner_center("bottom right corner")
    reply = checked_sort_reply(GOAL, board, "push the red moon to the top left corner", form="copy")
    assert reply.startswith("Red blocks to the top left corner: red moon: bottom right corner, ")
    assert read_checks(reply)[0][2][0] == ("red moon", False)
    assert read_checks("Sure, I will sort the blocks <ACT>.") == []
    with pytest.raises(ValueError, match="form must be one of.*'quote'"):
        checked_sort_reply(GOAL, board, step, form="quote")


def test_the_copy_left_form_states_each_groups_verdict_and_the_step_copies_the_first_left_block():
    board = _board({"red moon": True, "red pentagon": True})
    # the expert's step is the group's second listed block: "Left:" names it first
    reply = checked_sort_reply(GOAL, board, "push the blue cube to the bottom right corner", form="copy_left")
    assert reply == ("Red blocks to the top left corner: red moon: top left corner, red pentagon: top left corner. "
                     "Left: none. Blue blocks to the bottom right corner: blue moon: no corner, blue cube: no corner. "
                     "Left: blue cube, blue moon. So I will push the blue cube to the bottom right corner <ACT>.")
    assert read_left(reply) == [[], ["blue cube", "blue moon"]]
    assert read_checks(reply) == read_checks(checked_sort_reply(GOAL, board, "push the blue cube to the bottom right corner"))
    other = checked_sort_reply(GOAL, board, "push the blue moon to the bottom right corner", form="copy_left")
    assert read_left(other)[-1] == ["blue moon", "blue cube"] and cd.step_from_reply(other).startswith("push the blue moon")
    assert read_left(checked_sort_reply(GOAL, board, "push the blue cube to the bottom right corner", form="copy")) == []


def test_on_the_experts_sort_episode_every_checked_reply_names_its_frames_step(tmp_path):
    from lcb_ros.planner.object_tokens import corner_contents_text
    from sim_bridge.constants import BLOCKS_8
    from sim_bridge.dataset import EpisodeDataset, generate

    generate(tmp_path, ["sort"], 1, seed=23000, workers=1, progress=False)
    (episode,) = [EpisodeDataset(tmp_path)[0]]
    assert episode.success
    cfg, rng = cd.ChatDataConfig(short_prob=0.0, sort_checks=True), random.Random(0)
    checked = 0
    for t in range(0, len(episode), 7):
        sample = cd.episode_step_sample(episode, t, rng, cfg)
        if sample.form == "long_horizon:stop":
            continue
        reply = sample.conversation[-1]["content"]
        assert cd.step_from_reply(reply) == episode.low_level_instructions[t] == sample.target, (t, reply)
        # each "X in" / "X not in" is what the planner's scene text says of that corner
        contents = dict(c.split(": ") for c in corner_contents_text(
            {n: episode.blocks_xy[t, j] for j, n in enumerate(BLOCKS_8)}).split("; "))
        groups = read_checks(reply)
        assert len(groups) == reply.count(" blocks to the ") >= 1
        for colour, corner, said in groups:
            assert corner == episode.meta["goal"]["assignment"][colour]
            assert [name for name, _ in said] == [n for n in BLOCKS_8 if n.startswith(colour + " ")]
            for name, said_in in said:
                assert (name in contents[corner].split(", ")) == said_in, (t, reply)
        checked += 1
    assert checked > 20
    # the Left forms: each "Left:" names the blocks its checks say are not in, and the step is the
    # first name of the first one with a name, sent to its group's corner
    n_groups = len(episode.meta["goal"]["assignment"])
    for form, all_groups, all_lefts in (("copy_left", False, True), ("copy_left_all", True, True),
                                        ("copy_all", True, False)):
        form_cfg = cd.ChatDataConfig(short_prob=0.0, sort_checks=True, sort_check_form=form)
        for t in range(0, len(episode), 7):
            sample = cd.episode_step_sample(episode, t, rng, form_cfg)
            if sample.form == "long_horizon:stop":
                continue
            reply = sample.conversation[-1]["content"]
            groups, lefts = read_checks(reply), read_left(reply)
            assert (len(groups) == n_groups) if all_groups else (len(groups) == len(lefts)), (form, reply)
            assert (len(lefts) == len(groups)) if all_lefts else (all(not left for left in lefts[:-1]) and lefts[-1])
            for (_, _, said), left in zip(groups, lefts):
                assert sorted(left) == sorted(name for name, said_in in said if not said_in), (form, reply)
            k = next(i for i, left in enumerate(lefts) if left)
            assert sample.target == episode.low_level_instructions[t] == f"push the {lefts[k][0]} to the {groups[k][1]}"
            if form == "copy_left":
                assert k == len(lefts) - 1 and len(groups) <= n_groups
    # an unnamed request's episode made with sort_unnamed="fixed" sorts to the fixed map
    from sim_bridge.constants import SORT_FIXED_ASSIGNMENT

    generate(tmp_path / "fixed", ["sort"], 1, seed=23000, workers=1, progress=False, sort_unnamed="fixed")
    fixed = EpisodeDataset(tmp_path / "fixed")[0]
    assert fixed.instruction == episode.instruction == "sort the blocks by color into corners"
    assert fixed.success and fixed.meta["goal"]["assignment"] == SORT_FIXED_ASSIGNMENT != episode.meta["goal"]["assignment"]
    replies = [cd.episode_step_sample(fixed, t, rng, cfg).conversation[-1]["content"] for t in range(0, len(fixed), 9)]
    assert {(c, k) for r in replies for c, k, _ in read_checks(r)} <= set(SORT_FIXED_ASSIGNMENT.items())
    # short mode and the plain config keep the short and stage answers
    assert cd.episode_step_sample(episode, 0, rng, cd.ChatDataConfig(short_prob=1.0, sort_checks=True)) \
        .conversation[-1]["content"] in dict(cd.SHORT_ANSWERS)
    assert cd.episode_step_sample(episode, 0, rng, cd.ChatDataConfig(short_prob=0.0)).conversation[-1]["content"] == \
        cd.LONG_HORIZON_ANSWERS["start"].format(i=episode.low_level_instructions[0])


def test_the_longest_checked_reply_fits_the_decoding_budget_and_configs_are_checked(tmp_path):
    from transformers import AutoTokenizer

    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.configuration_planner import SORT_CHECK_NEW_TOKENS
    from lcb_ros.planner.llm_loading import default_tokenizer_dir
    from lcb_ros.planner.tokens import add_planner_tokens
    from sim_bridge.constants import BLOCKS_8, CORNERS
    from sim_bridge.tasks.higher import corner_center

    tokenizer = AutoTokenizer.from_pretrained(str(default_tokenizer_dir()))
    add_planner_tokens(tokenizer)
    # every colour order and corner map, the last group unplaced in each other corner: the longest
    # replies (the copied clause "top left corner" is longer than "no corner")
    colours = list(dict.fromkeys(n.split()[0] for n in BLOCKS_8))
    longest = dict.fromkeys(SORT_CHECK_NEW_TOKENS, 0)
    for order in itertools.permutations(colours):
        for corners in itertools.permutations(CORNERS):
            goal = {"assignment": dict(zip(order, corners)),
                    "order": [n for c in order for n in BLOCKS_8 if n.split()[0] == c]}
            group = [n for n in BLOCKS_8 if n.split()[0] == order[-1]]
            for wrong in corners[:-1]:
                board = {n: corner_center(wrong if n in group else goal["assignment"][n.split()[0]]) for n in BLOCKS_8}
                for form in longest:
                    replies = [checked_sort_reply(goal, board, f"push the {n} to the {corners[-1]}", form) for n in group]
                    assert all(r.count("blocks to the") == 4 for r in replies)
                    longest[form] = max(longest[form], *(len(ids) for ids in tokenizer(replies)["input_ids"]))
            # copy_left_all checks every group, so its longest reply has every group left, each block
            # in another colour's corner
            shifted = {c: corners[(k + 1) % 4] for k, c in enumerate(order)}
            board = {n: corner_center(shifted[n.split()[0]]) for n in BLOCKS_8}
            first = [n for n in BLOCKS_8 if n.split()[0] == order[0]]
            replies = [checked_sort_reply(goal, board, f"push the {n} to the {corners[0]}", "copy_left_all") for n in first]
            assert all(r.count("Left: ") == 4 and "none" not in r for r in replies)
            longest["copy_left_all"] = max(longest["copy_left_all"], *(len(ids) for ids in tokenizer(replies)["input_ids"]))
    # each budget holds its form's longest reply, and is not needlessly long (decoding costs)
    assert all(longest[f] <= budget < longest[f] + 24 for f, budget in SORT_CHECK_NEW_TOKENS.items()), longest
    assert longest == {"verdict": 83, "copy": 105, "copy_left": 126, "copy_left_all": 139,
                       "copy_all": 126}      # the numbers configuration_planner quotes

    with pytest.raises(ValueError, match="sort_checks needs scene_corners.*False"):
        PlannerConfig(sort_checks=True)
    with pytest.raises(ValueError, match=f"max_new_tokens >= {SORT_CHECK_NEW_TOKENS['verdict']}.*got 64"):
        PlannerConfig(sort_checks=True, scene_corners=True, scene_text=True, object_tokens=True,
                      detector={"num_block_slots": 8, "image_width": 160, "image_height": 90}, max_new_tokens=64)
    objects = dict(sort_checks=True, scene_corners=True, scene_text=True, object_tokens=True,
                   detector={"num_block_slots": 8, "image_width": 160, "image_height": 90})
    with pytest.raises(ValueError, match="needs scene_corners_form 'by_block', got 'by_corner'"):
        PlannerConfig(sort_check_form="copy", max_new_tokens=128, **objects)
    with pytest.raises(ValueError, match=f"max_new_tokens >= {SORT_CHECK_NEW_TOKENS['copy']}.*got 96"):
        PlannerConfig(sort_check_form="copy", scene_corners_form="by_block", max_new_tokens=96, **objects)
    with pytest.raises(ValueError, match=f"'copy_left' needs max_new_tokens >= {SORT_CHECK_NEW_TOKENS['copy_left']}.*got 128"):
        PlannerConfig(sort_check_form="copy_left", scene_corners_form="by_block", max_new_tokens=128, **objects)
    PlannerConfig(sort_check_form="copy_left", scene_corners_form="by_block", max_new_tokens=144, **objects)
    with pytest.raises(ValueError, match=f"'copy_left_all' needs max_new_tokens >= {SORT_CHECK_NEW_TOKENS['copy_left_all']}.*got 144"):
        PlannerConfig(sort_check_form="copy_left_all", scene_corners_form="by_block", max_new_tokens=144, **objects)
    with pytest.raises(ValueError, match="sort_check_form must be.*'quote'"):
        PlannerConfig(sort_check_form="quote")
