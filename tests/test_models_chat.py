"""Chat data: every template form of the paper is produced, in the right proportions, and bad
input names the bad value."""
from __future__ import annotations

import random
from types import SimpleNamespace

import pytest

from lcb_ros import chat_data as cd


def _episode(family, instruction, lows, stages):
    return SimpleNamespace(family=family, instruction=instruction, low_level_instructions=lows, stages=stages)


BASIC = _episode("block_to_block", "push the red moon to the blue cube", ["push the red moon to the blue cube"] * 3,
                 ["start", "regular", "regular"])
SORT = _episode("sort", "sort the blocks by color into corners",
                ["push the red moon to the top left corner"] * 2 + ["push the blue cube to the top right corner"] * 2,
                ["start", "regular", "transition", "stop"])
REASON = _episode("reasoning", "push the block closest to the top right corner to the other block of the same color",
                  ["push the blue moon to the blue cube"] * 2, ["start", "regular"])


def test_every_template_form_is_produced():
    rng, cfg = random.Random(0), cd.ChatDataConfig()
    samples = [cd.episode_step_sample(BASIC, t % 3, rng, cfg) for t in range(3000)]
    users = " ".join(s.conversation[0]["content"] for s in samples)
    answers = {s.conversation[-1]["content"] for s in samples}
    for template in cd.QUESTION_TEMPLATES:
        assert cd.question("push the red moon to the blue cube", template) in users
    for phrase in cd.explain_first_phrases():
        assert phrase in users, phrase
    for text, _ in cd.SHORT_ANSWERS:
        assert text in answers
    for template in cd.DETAILED_ANSWERS:
        assert template.format(i="push the red moon to the blue cube") in answers
    share = sum(s.form == "explain_first" for s in samples) / len(samples)
    assert 0.17 < share < 0.23
    assert {s.mode for s in samples} == {"short", "full"}
    assert all(s.actionable and s.target == "push the red moon to the blue cube" for s in samples)
    # explain-first is always answered in the detailed form
    assert all("I " in s.conversation[-1]["content"] for s in samples if s.form == "explain_first")


def test_short_answers_start_with_the_canonical_draft_most_often():
    rng, cfg = random.Random(1), cd.ChatDataConfig(explain_first_prob=0.0, short_prob=1.0)
    answers = [cd.episode_step_sample(BASIC, 0, rng, cfg).conversation[-1]["content"] for _ in range(1000)]
    assert 0.55 < answers.count("Sure, <ACT>.") / len(answers) < 0.65


def test_explain_first_phrases_cover_both_placements():
    phrases = cd.explain_first_phrases()
    assert "First, explain the desired action before acting." in phrases
    assert "Prior to acting, verbalize the next step you are going to do." in phrases
    assert len(phrases) == len(set(phrases)) == 3 * 2 * 3 * 2 * 2


def test_long_horizon_stages_and_previous_subgoal():
    rng, cfg = random.Random(0), cd.ChatDataConfig(short_prob=0.0)
    by_stage = {SORT.stages[t]: cd.episode_step_sample(SORT, t, rng, cfg) for t in range(4)}
    assert by_stage["start"].conversation[0]["content"] == "Sort the blocks by color into corners."
    assert "The previous step was: push the red moon to the top left corner." in by_stage["transition"].conversation[0]["content"]
    assert by_stage["transition"].conversation[-1]["content"] == \
        "That step is done. Next, I will push the blue cube to the top right corner <ACT>."
    assert by_stage["regular"].form == "long_horizon:regular"
    stop = by_stage["stop"]
    assert not stop.actionable and stop.target is None and stop.form == "long_horizon:stop"


def test_reasoning_answers_the_abstract_goal_with_the_concrete_step():
    rng, cfg = random.Random(0), cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0)
    s = cd.episode_step_sample(REASON, 0, rng, cfg)
    assert s.form == "reasoning" and "closest to the top right corner" in s.conversation[0]["content"]
    assert "push the blue moon to the blue cube <ACT>." in s.conversation[-1]["content"]
    assert s.target == "push the blue moon to the blue cube"


def test_replay_and_prompt_files():
    s = cd.replay_sample("What is 2 + 2?", "2 + 2 equals 4.", "short")
    assert s.form == "replay" and not s.actionable and s.target is None
    assert s.conversation[-1]["content"] == "2 + 2 equals 4."
    with pytest.raises(ValueError, match="Sure, <ACT>."):
        cd.replay_sample("Hi", "Sure, <ACT>.", "short")
    train, held = cd.load_lines("general_prompts_train.txt"), cd.load_lines("general_prompts_heldout.txt")
    assert len(held) >= 30 and not set(train) & set(held)
    templates = cd.heldout_templates()
    assert len(templates) >= 10 and not set(templates) & set(cd.QUESTION_TEMPLATES)
    assert all("{i}" in t for t in templates)


def test_bad_inputs_name_the_value():
    rng, cfg = random.Random(0), cd.ChatDataConfig()
    with pytest.raises(ValueError, match="instruction must be non-empty text, got ''"):
        cd.actionable_sample("", "push the red moon", rng, cfg)
    with pytest.raises(ValueError, match="'middle'"):
        cd.long_horizon_sample("sort", "push x", "middle", None, rng, cfg)
    with pytest.raises(ValueError, match="1.5"):
        cd.ChatDataConfig(explain_first_prob=1.5)


def test_inference_request_matches_the_training_forms():
    from lcb_ros.chat_data import long_horizon_user_message, request_message, step_from_reply

    assert request_message("block_to_block", "push the red moon to the blue cube") == \
        "Can you push the red moon to the blue cube?"
    assert step_from_reply("That step is done. Next, I will push the red moon to the top left corner <ACT>.") \
        == "push the red moon to the top left corner"
    assert step_from_reply("Sure, <ACT>.") is None
    first = request_message("sort", "sort the blocks by color into corners")
    assert first == long_horizon_user_message("sort the blocks by color into corners", None)
    later = request_message("sort", "sort the blocks by color into corners",
                            "I will keep going: push the blue cube to the top right corner <ACT>.")
    assert later.endswith("The previous step was: push the blue cube to the top right corner.")


def test_scene_questions_name_the_block_closest_to_the_corner_and_skip_ties():
    import random

    from lcb_ros.chat_data import scene_question_sample
    from sim_bridge.constants import CORNERS

    rng = random.Random(0)
    corner_xy = dict(CORNERS)
    for _ in range(20):
        blocks = {"red moon": (0.20, -0.25), "blue cube": (0.55, 0.25)}
        s = scene_question_sample(blocks, rng)
        corner = next(c for c in corner_xy if c in s.conversation[0]["content"])
        cx, cy = corner_xy[corner]
        nearest = min(blocks, key=lambda n: (blocks[n][0] - cx) ** 2 + (blocks[n][1] - cy) ** 2)
        assert s.conversation[1]["content"] == f"The {nearest} is closest to the {corner}."
        assert s.form == "scene_question" and s.target is None and "<ACT>" not in s.conversation[1]["content"]
    # two blocks at the same distance from every corner's point of view: no question
    assert scene_question_sample({"red moon": (0.3, 0.0), "blue cube": (0.3, 0.0)}, rng) is None
    assert scene_question_sample({"red moon": (0.3, 0.0)}, rng) is None


def test_reasoning_with_block_positions_states_the_first_hop_and_keeps_going_after_the_block_moved():
    import numpy as np

    from sim_bridge.constants import BLOCKS_8, CORNERS

    start = np.array([[0.45, 0.0]] * 8, np.float32) + np.arange(8, dtype=np.float32)[:, None] * [0.0, 0.03]
    start[BLOCKS_8.index("blue moon")] = np.array(CORNERS["top right corner"]) + [0.02, -0.02]   # closest
    moved = start.copy()
    moved[BLOCKS_8.index("blue moon")] = [0.45, -0.2]                 # pushed away: no longer closest
    instruction = "There is a block that is closest to the top right corner. Push that block to the other block of the same color."
    episode = SimpleNamespace(family="reasoning", instruction=instruction, stages=["start", "regular", "regular"],
                              low_level_instructions=["push the blue moon to the blue cube"] * 3,
                              blocks_xy=np.stack([start, start, moved]),
                              meta={"goal": {"block": "blue moon", "target_block": "blue cube",
                                             "corner": "top right corner", "attribute": "color"}})
    rng, cfg = random.Random(0), cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0)
    first = cd.episode_step_sample(episode, 0, rng, cfg)
    assert first.conversation == [
        {"role": "user", "content": instruction},
        {"role": "assistant", "content": "The blue moon is closest to the top right corner, so I will push the blue moon "
                                         "to the blue cube <ACT>."}]
    assert first.form == "reasoning" and first.target == "push the blue moon to the blue cube"
    # what the planner says at a re-plan is what it reads back from its own reply
    assert cd.request_message("reasoning", instruction, first.conversation[-1]["content"]) == \
        f"{instruction} The previous step was: push the blue moon to the blue cube."
    later = [cd.episode_step_sample(episode, 2, rng, cfg) for _ in range(20)]
    assert {s.form for s in later} == {"reasoning:continue"}      # the frame no longer shows the first hop
    assert later[0].conversation[-1]["content"] == "I will keep going: push the blue moon to the blue cube <ACT>."
    still = {cd.episode_step_sample(episode, 1, rng, cfg).form for _ in range(40)}
    assert still == {"reasoning", "reasoning:continue"}
