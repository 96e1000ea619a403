"""Planner chat data for the arm tasks: every form carries the right target, chains follow the
sampler, evaluation paraphrases never appear, and the sampling is seeded."""
import json
from types import SimpleNamespace

import pytest

from lcb_ros.chat_data import ChatDataConfig
from lcb_ros.panda_chat_data import (PandaChatConfig, chain_request, chain_samples, panda_chat_samples,
                                     write_jsonl)
from lcb_ros.planner.tokens import ACT_TOKEN
from sim_bridge.panda.chains import sample_chain
from sim_bridge.panda.phrasings import phrasings
from sim_bridge.panda.tasks import TASK_NAMES


def episodes():
    out = []
    for i, task in enumerate(("open_drawer", "lift_red_block", "turn_on_led")):
        text = phrasings(task, "train")[i]
        out.append(SimpleNamespace(family=task, instruction=text, low_level_instructions=[text] * 5, seed=i,
                                   success=True))
    return out


def test_samples_are_seeded_and_every_actionable_target_is_the_demonstrated_instruction():
    eps = episodes()
    a = panda_chat_samples(eps, 300, seed=4)
    b = panda_chat_samples(eps, 300, seed=4)
    assert [s.conversation for s in a] == [s.conversation for s in b] and len(a) == 300
    forms = {s.form.split(":")[0] for s in a}
    assert {"question", "rephrased", "explain_first", "long_horizon"} <= forms
    by_task = {e.family: e.instruction for e in eps}
    for s in a:
        if s.form in ("question", "rephrased", "explain_first"):
            assert s.actionable and s.target == by_task[s.meta["task"]]
        if s.form == "rephrased":
            assert by_task[s.meta["task"]] not in s.conversation[0]["content"]


def test_no_evaluation_paraphrase_is_ever_used():
    eval_phrases = {p for t in TASK_NAMES for p in phrasings(t, "eval")}
    for s in panda_chat_samples(episodes(), 400, seed=1, config=PandaChatConfig(chain_prob=0.5)):
        text = " ".join(turn["content"] for turn in s.conversation)
        assert not any(p in text for p in eval_phrases), text


def test_chain_samples_follow_the_sampled_chain_and_stop_without_act():
    import random

    samples = chain_samples(7, random.Random(0), ChatDataConfig(short_prob=0.0))   # full mode: the previous step is given
    _, tasks = sample_chain(7)
    assert [s.form for s in samples] == ["long_horizon:start"] + ["long_horizon:transition"] * 4 + ["long_horizon:stop"]
    request = samples[0].conversation[0]["content"]
    assert request.count(", then ") == 4 and all(s.meta["tasks"] == tasks for s in samples)
    for s, task in zip(samples[:5], tasks):
        assert s.actionable and s.target in phrasings(task, "train")
    assert not samples[-1].actionable and ACT_TOKEN not in samples[-1].conversation[-1]["content"]
    assert f"The previous step was: {samples[1].target}" in samples[2].conversation[0]["content"]


def test_bad_input_is_named(tmp_path):
    with pytest.raises(ValueError, match="0.8"):
        PandaChatConfig(rephrased_prob=0.8, chain_prob=0.4)
    with pytest.raises(ValueError, match="-2"):
        PandaChatConfig(chain_prob=-2)
    with pytest.raises(ValueError, match="0"):
        panda_chat_samples(episodes(), 0)
    with pytest.raises(ValueError, match="''"):
        chain_request(["open the drawer", ""])
    path = write_jsonl(panda_chat_samples(episodes(), 5), tmp_path / "chat.jsonl")
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    assert len(rows) == 5 and rows[0]["conversation"][-1]["role"] == "assistant"
