"""Chat data: every template form of the paper is produced, in the right proportions, and bad
input names the bad value."""
from __future__ import annotations

import random
import re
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
    rng, cfg = random.Random(0), cd.ChatDataConfig(short_prob=0.0, replan_every=1)
    by_stage = {SORT.stages[t]: cd.episode_step_sample(SORT, t, rng, cfg) for t in range(4)}
    assert by_stage["start"].conversation[0]["content"] == "Sort the blocks by color into corners."
    assert "The previous step was: push the red moon to the top left corner." in by_stage["transition"].conversation[0]["content"]
    assert by_stage["transition"].conversation[-1]["content"] == \
        "That step is done. Next, I will push the blue cube to the top right corner <ACT>."
    assert by_stage["regular"].form == "long_horizon:regular"
    stop = by_stage["stop"]
    assert not stop.actionable and stop.target is None and stop.form == "long_horizon:stop"


def test_long_horizon_samples_are_asked_as_a_replan_every_k_steps_asks_them():
    """At run time the planner is asked every k steps, with the step its own reply named k steps
    before (none at the first plan). Training asks each frame the same way: so the first period is
    answered in the start form, and a sub-goal that changed since the last re-plan is a transition
    on every frame where it did, not only on the one frame of the change."""
    a, b = "push the red moon to the top left corner", "push the blue cube to the top right corner"
    sort = _episode("sort", "sort the blocks by color into corners", [a] * 50 + [b] * 50,
                    ["start"] + ["regular"] * 49 + ["transition"] + ["regular"] * 49)
    rng, cfg = random.Random(0), cd.ChatDataConfig(short_prob=0.0, replan_every=40)
    samples = {t: cd.episode_step_sample(sort, t, rng, cfg) for t in (0, 39, 40, 49, 50, 60, 89, 90, 99)}
    for t in (0, 39):
        assert samples[t].form == "long_horizon:start"
        assert samples[t].conversation == [{"role": "user", "content": "Sort the blocks by color into corners."},
                                           {"role": "assistant", "content": f"First, I will {a} <ACT>."}]
    for t, form, previous, answer in ((40, "regular", a, a), (49, "regular", a, a), (50, "transition", a, b),
                                      (60, "transition", a, b), (89, "transition", a, b), (90, "regular", b, b),
                                      (99, "regular", b, b)):
        sample = samples[t]
        assert sample.form == f"long_horizon:{form}", t
        assert sample.conversation[0]["content"].endswith(f"The previous step was: {previous}."), t
        assert sample.conversation[-1]["content"] == cd.LONG_HORIZON_ANSWERS[form].format(i=answer), t
        assert sample.target == answer
    # the same user turn the evaluation sends after a reply that named the previous step
    reply = cd.LONG_HORIZON_ANSWERS["start"].format(i=a)
    assert samples[60].conversation[0]["content"] == cd.request_message("sort", sort.instruction, reply)
    with pytest.raises(ValueError, match="replan_every must be an int >= 1, got 0"):
        cd.ChatDataConfig(replan_every=0)


def test_a_short_mode_replan_is_trained_as_inference_asks_it():
    """A short reply states no step, so request_message asks every short-mode re-plan without
    one; training must not give the previous step only there, or the planner reads its step from
    text that inference never sends."""
    rng = random.Random(0)
    short, full = cd.ChatDataConfig(short_prob=1.0, replan_every=1), cd.ChatDataConfig(short_prob=0.0, replan_every=1)
    for t in range(3):   # start, regular, transition
        sample = cd.episode_step_sample(SORT, t, rng, short)
        previous_reply = cd.short_answer(rng)
        assert sample.mode == "short" and sample.conversation[0]["content"] == \
            cd.request_message("sort", SORT.instruction, previous_reply)
        assert sample.target == SORT.low_level_instructions[t]
    # full mode: the previous step comes back from the planner's own reply, and training gives it
    transition = cd.episode_step_sample(SORT, 2, rng, full)
    previous_reply = cd.LONG_HORIZON_ANSWERS["regular"].format(i=SORT.low_level_instructions[1])
    assert transition.conversation[0]["content"] == cd.request_message("sort", SORT.instruction, previous_reply)
    assert "The previous step was" in transition.conversation[0]["content"]


def test_without_sort_previous_step_every_sort_replan_is_asked_and_trained_as_the_first():
    """sort_previous_step=False: the planner must read the step from the board, so no sort user
    turn carries the previous step, in training or at run time; reasoning requests still do."""
    rng, cfg = random.Random(0), cd.ChatDataConfig(short_prob=0.0, replan_every=1, sort_previous_step=False)
    first = cd.long_horizon_user_message(SORT.instruction, None)
    reply = cd.LONG_HORIZON_ANSWERS["regular"].format(i=SORT.low_level_instructions[0])
    assert cd.request_message("sort", SORT.instruction, reply, sort_previous_step=False) == first
    for t, low in enumerate(SORT.low_level_instructions[:3]):    # start, regular, transition frames
        sample = cd.episode_step_sample(SORT, t, rng, cfg)
        assert sample.conversation == [{"role": "user", "content": first},
                                       {"role": "assistant", "content": cd.LONG_HORIZON_ANSWERS["start"].format(i=low)}], t
        assert sample.form == "long_horizon:start" and sample.target == low
    assert cd.episode_step_sample(SORT, 3, rng, cfg).form == "long_horizon:stop"
    assert "The previous step was" in cd.request_message("reasoning", REASON.instruction, reply,
                                                         sort_previous_step=False)


def test_a_short_mode_reasoning_replan_carries_no_previous_step():
    import numpy as np

    from sim_bridge.constants import BLOCKS_8
    # t = 0: the blue moon is closest to the top right corner; t = 1: pushed away, so the row is a
    # re-plan ("reasoning:continue"), which full mode asks with the previous step and short mode without
    board = np.array([[0.45, -0.2 + 0.05 * i] for i in range(8)], np.float32)
    moved = board.copy()
    board[BLOCKS_8.index("blue moon")] = (0.17, 0.28)
    episode = SimpleNamespace(family="reasoning", instruction="push the block closest to the top right corner "
                              "to the other block of the same color", low_level_instructions=["push the blue moon "
                              "to the blue cube"] * 2, blocks_xy=np.stack([board, moved]),
                              meta={"goal": {"corner": "top right corner", "block": "blue moon"}})
    for short_prob, carries in ((1.0, False), (0.0, True)):
        sample = cd.episode_step_sample(episode, 1, random.Random(0), cd.ChatDataConfig(short_prob=short_prob))
        assert sample.form == "reasoning:continue"
        assert ("The previous step was: push the blue moon to the blue cube." in sample.conversation[0]["content"]) \
            is carries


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


@pytest.mark.parametrize("request_text", ["Could you nudge the red moon over until it touches the blue cube?",
                                          "Bring the red moon together with the blue cube, please.",
                                          "What is left of the red moon?"])
def test_a_request_worded_as_a_sentence_is_asked_as_written(request_text):
    # a paraphrase or a user's question; wrapping it gave "Can you Could you ...??"
    assert cd.request_message("block_to_block", request_text) == request_text
    assert cd.request_message(None, "  " + request_text + " ") == request_text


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


def test_partner_questions_name_the_one_other_block_sharing_the_attribute():
    from lcb_ros.chat_data import partner_question_sample
    from sim_bridge.constants import BLOCKS_8

    rng = random.Random(0)
    seen = set()
    for _ in range(60):
        s = partner_question_sample({n: (0.3, 0.0) for n in BLOCKS_8}, rng)
        block, attribute = re.fullmatch(r"Which block has the same (color|shape) as the (.+)\?",
                                        s.conversation[0]["content"]).group(2, 1)
        part = 0 if attribute == "color" else 1
        (partner,) = [n for n in BLOCKS_8 if n != block and n.split()[part] == block.split()[part]]
        assert s.conversation[1]["content"] == f"The {partner} has the same {attribute} as the {block}."
        assert s.form == "partner_question" and s.target is None
        seen.add(attribute)
    assert seen == {"color", "shape"}
    # the red moon's colour partner is off the board; the blue moon still shares its shape
    s = partner_question_sample({"red moon": (0.3, 0.0), "blue moon": (0.4, 0.0)}, rng)
    assert "same shape" in s.conversation[0]["content"]
    assert partner_question_sample({"red moon": (0.3, 0.0), "green star": (0.4, 0.0)}, rng) is None


def test_two_hop_reasoning_answers_state_the_partner_before_the_step():
    episode = SimpleNamespace(family="reasoning", instruction="There is a block that is closest to the top left corner. "
                              "Push that block to the other block of the same shape.", stages=["start"],
                              low_level_instructions=["push the red moon to the blue moon"], blocks_xy=None,
                              meta={"goal": {"block": "red moon", "target_block": "blue moon",
                                             "corner": "top left corner", "attribute": "shape"}})
    import numpy as np

    from sim_bridge.constants import BLOCKS_8, CORNERS

    xy = np.full((8, 2), [0.45, 0.1], np.float32) + np.arange(8, dtype=np.float32)[:, None] * [0.0, 0.02]
    xy[BLOCKS_8.index("red moon")] = np.array(CORNERS["top left corner"]) + [0.02, 0.02]
    episode.blocks_xy = xy[None]
    cfg = cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0, reasoning_hops=2)
    answer = cd.episode_step_sample(episode, 0, random.Random(0), cfg).conversation[1]["content"]
    assert answer == ("The red moon is closest to the top left corner. The other block of the same shape is the "
                      "blue moon, so I will push the red moon to the blue moon <ACT>.")
    assert cd.step_from_reply(answer) == "push the red moon to the blue moon"   # what a re-plan is told
    # corner first: the corner the request names, then the block, in answers and scene questions alike
    corner_first = cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0, reasoning_hops=2, first_hop_form="corner_first")
    answer = cd.episode_step_sample(episode, 0, random.Random(0), corner_first).conversation[1]["content"]
    assert answer == ("The block closest to the top left corner is the red moon. The other block of the same shape is "
                      "the blue moon, so I will push the red moon to the blue moon <ACT>.")
    assert cd.step_from_reply(answer) == "push the red moon to the blue moon"
    # the value form's second hop is its scene clause's phrase: the word the two blocks share
    by_value = cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0, reasoning_hops=2, partner_form="value")
    answer_value = cd.episode_step_sample(episode, 0, random.Random(0), by_value).conversation[1]["content"]
    assert answer_value == ("The red moon is closest to the top left corner. Of the same shape, the other moon is "
                            "the blue moon, so I will push the red moon to the blue moon <ACT>.")
    assert cd.step_from_reply(answer_value) == "push the red moon to the blue moon"
    assert cd.partner_phrase("red moon", "shape", "blue moon", "value") == "the other moon is the blue moon"
    assert cd.partner_phrase("red moon", "color", "red pentagon", "value") == "the other red block is the red pentagon"
    assert cd.partner_phrase("red moon", "color", "red pentagon", "label") == "same color: red pentagon"
    # the keyed form: label clauses; the answer puts the attribute and the block right before the partner
    keyed = cd.ChatDataConfig(explain_first_prob=0.0, short_prob=0.0, reasoning_hops=2, partner_form="keyed",
                              first_hop_form="corner_first")
    answer_keyed = cd.episode_step_sample(episode, 0, random.Random(0), keyed).conversation[1]["content"]
    assert answer_keyed == ("The block closest to the top left corner is the red moon. The block of the same shape as "
                            "the red moon is the blue moon, so I will push the red moon to the blue moon <ACT>.")
    assert cd.step_from_reply(answer_keyed) == "push the red moon to the blue moon"
    assert cd.partner_phrase("red moon", "shape", "blue moon", "keyed") == "same shape: blue moon"
    with pytest.raises(ValueError, match="partner_form.*'other'"):
        cd.ChatDataConfig(partner_form="other")
    question, reply = cd.scene_question_sample({"red moon": xy[0].tolist(), "blue cube": (0.55, 0.25)},
                                               random.Random(1), form="corner_first").conversation
    corner = question["content"].removeprefix("Which block is closest to the ").removesuffix("?")
    assert reply["content"].startswith(f"The block closest to the {corner} is the ")
    # what the hop benchmark reads back, from an answer or a scene text of either form
    assert cd.block_named_closest(answer, "top left corner", "corner_first") == "red moon"
    assert cd.block_named_closest(answer, "top right corner", "corner_first") is None
    scene = "Scene: the green cube is closest to the bottom left corner; the red moon is closest to the top left corner."
    assert cd.block_named_closest(scene, "top left corner", "block_first") == "red moon"
    with pytest.raises(ValueError, match="first_hop_form.*'middle'"):
        cd.ChatDataConfig(first_hop_form="middle")
    with pytest.raises(ValueError, match="reasoning_hops must be 1 or 2, got 3"):
        cd.ChatDataConfig(reasoning_hops=3)
    with pytest.raises(ValueError, match="partner_question_prob.*-0.1"):
        cd.ChatDataConfig(partner_question_prob=-0.1)
