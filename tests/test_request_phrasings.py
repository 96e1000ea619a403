"""Training paraphrases of the pushing requests: apart from the held-out split, fillable, asked as written."""
import random
import re

import pytest

from lcb_ros.chat_data import request_message
from lcb_ros.evaluation.paraphrase import paraphrase_templates
from lcb_ros.request_phrasings import train_paraphrase_request, train_paraphrase_templates
from sim_bridge.constants import LT5


def _normalised(template: str) -> str:
    return re.sub(r"[^a-z{} ]", "", template.lower()).strip()


def test_no_training_paraphrase_is_a_held_out_one():
    train = {_normalised(t) for ts in train_paraphrase_templates().values() for t in ts}
    held_out = {_normalised(t) for ts in paraphrase_templates().values() for t in ts}
    assert train and not train & held_out


def test_every_lt5_family_has_training_paraphrases_that_fill_and_are_asked_as_written():
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    templates = train_paraphrase_templates()
    assert set(LT5) | {"point_to_block"} <= set(templates)
    env = PushingEnv(PushingEnvConfig(render=False))
    try:
        for family in (*LT5, "point_to_block"):
            env.reset(seed=5, family=family)
            for k in range(len(templates[family])):
                text = train_paraphrase_request(env.task_info, random.Random(k))
                assert "{" not in text and env.task_info.goal["block"] in text
                # a sentence goes to the planner unwrapped, as the held-out split's requests do
                assert request_message(family, text, None) == text
        env.reset(seed=5, family="sort")
        with pytest.raises(ValueError, match="'sort'"):
            train_paraphrase_request(env.task_info, random.Random(0))
    finally:
        env.close()
