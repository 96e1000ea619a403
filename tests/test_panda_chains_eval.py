"""Chain evaluation (CALVIN protocol) in-process: same seed -> same chain and outcome; one reset per
chain; the first failure ends the chain; the subtask budget; the 1..5-in-a-row arithmetic; the
planner sees the static camera and the current subtask's instruction; workers speak JSON."""
import hashlib
import json
from types import SimpleNamespace

import numpy as np
import pytest

from lcb_ros.evaluation.chains import (ChainEvalConfig, completed_in_a_row, evaluate_chains, markdown, run_chain,
                                       summarise_chains)
from lcb_ros.evaluation.conditioners import LCBConditioner, OracleLanguage
from lcb_ros.policy.runner import ActResult
from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
from sim_bridge.panda.experts import make_expert
from sim_bridge.panda.oracle import run_expert_chain


class HashEncoder:
    dim = 16

    def encode_one(self, text):
        digest = hashlib.sha256(text.encode()).digest()
        return np.frombuffer(digest[:16], np.uint8).astype(np.float32) / 255.0


class ExpertRunner:
    """A 'policy' that is the scripted expert of the env's current task (re-made at each subtask)."""

    def __init__(self, env):
        self.env, self.latents = env, []

    def reset(self):
        self.expert = make_expert(self.env.task.name)
        self.expert.reset(self.env)

    def act(self, obs, latent, age):
        self.latents.append(latent)
        return ActResult(self.expert.act(self.env).astype(np.float32), False, "ok")


class HoldRunner:
    def reset(self):
        pass

    def act(self, obs, latent, age):
        return ActResult(np.zeros(7, np.float32), True, "no_latent")


class CountingEnv(PandaEnv):
    resets = begins = 0

    def reset(self, *a, **k):
        self.resets += 1
        return super().reset(*a, **k)

    def begin_task(self, *a, **k):
        self.begins += 1
        return super().begin_task(*a, **k)


@pytest.fixture(scope="module")
def env():
    e = CountingEnv(PandaEnvConfig(render=False))
    yield e
    e.close()


def test_experts_through_the_eval_loop_match_the_scripted_chain_and_reset_once(env):
    cfg = ChainEvalConfig(chains=1)
    env.resets = env.begins = 0
    chain = run_chain(env, OracleLanguage(HashEncoder()), ExpertRunner(env), 3, cfg)
    # reset() begins the first subtask itself; every later one is begun from the current state
    assert env.resets == 1 and env.begins == len(chain["subtasks"])
    expected = run_expert_chain(env, 3)
    assert [(s["task"], s["success"]) for s in chain["subtasks"]] == expected
    assert chain["tasks"][:len(expected)] == [t for t, _ in expected] and len(chain["tasks"]) == 5
    assert chain["completed"] == completed_in_a_row(chain["subtasks"])
    assert all(s["steps"] <= 360 for s in chain["subtasks"])


def test_same_seed_gives_the_same_chain_and_outcome(env):
    cfg = ChainEvalConfig(chains=1, max_steps=120)
    a = run_chain(env, OracleLanguage(HashEncoder()), ExpertRunner(env), 11, cfg)
    b = run_chain(env, OracleLanguage(HashEncoder()), ExpertRunner(env), 11, cfg)
    assert a == b
    other = run_chain(env, OracleLanguage(HashEncoder()), HoldRunner(), 12, ChainEvalConfig(chains=1, max_steps=2))
    assert other["tasks"] != a["tasks"]


def test_the_first_failure_ends_the_chain_after_the_subtask_budget(env):
    env.resets = env.begins = 0
    chain = run_chain(env, OracleLanguage(HashEncoder()), HoldRunner(), 5, ChainEvalConfig(chains=1, max_steps=7))
    assert len(chain["subtasks"]) == 1 and chain["completed"] == 0
    assert chain["subtasks"][0]["steps"] == 7 and chain["subtasks"][0]["held_steps"] == 7
    assert env.resets == 1 and env.begins == 1


def test_oracle_language_latent_is_the_current_subtasks_instruction(env):
    runner = ExpertRunner(env)
    enc = HashEncoder()
    chain = run_chain(env, OracleLanguage(enc), runner, 3, ChainEvalConfig(chains=1, max_steps=360))
    ok = [s for s in chain["subtasks"] if s["success"]]
    assert len(ok) >= 2
    expected = [enc.encode_one(s["instruction"]) for s in chain["subtasks"] for _ in range(s["steps"])]
    assert len(runner.latents) == len(expected)
    assert all(np.array_equal(a, b) for a, b in zip(runner.latents, expected))


class FakePlanner:
    config = SimpleNamespace(sort_previous_step=True)

    def __init__(self):
        self.calls = []

    def plan(self, image, conversation, mode="short"):
        self.calls.append((image.shape, conversation[-1]["content"]))
        return type("R", (), {"z_act": np.ones(16, np.float32), "text": "Sure, <ACT>."})()


def test_lcb_replans_at_each_subtask_start_and_every_period_from_the_static_camera():
    env = PandaEnv(PandaEnvConfig(render=True))
    try:
        planner = FakePlanner()
        runner = ExpertRunner(env)
        cfg = ChainEvalConfig(chains=1, replan_every=30, planner_delay_steps=2)
        chain = run_chain(env, LCBConditioner(planner), runner, 3, cfg)
    finally:
        env.close()
    per_subtask = [-(-s["steps"] // 30) for s in chain["subtasks"]]
    assert [s["plans"] for s in chain["subtasks"]] == per_subtask
    assert len(planner.calls) == sum(per_subtask)
    assert all(shape == (200, 200, 3) for shape, _ in planner.calls)
    requests = [c for _, c in planner.calls]
    # the planner hears each subtask's instruction as planner_node would send it
    from lcb_ros.chat_data import request_message
    asked = [request_message(None, s["instruction"]) for s in chain["subtasks"]]
    assert requests[0] == asked[0]
    assert set(requests) == set(asked)
    # async: the first latent of every subtask arrives planner_delay_steps late
    assert runner.latents[0] is None and runner.latents[1] is None and runner.latents[2] is not None


def test_summary_arithmetic_success_in_a_row_and_average_length():
    def chain(*flags):
        return {"subtasks": [{"task": f"t{i}", "success": f} for i, f in enumerate(flags)]}

    summary = summarise_chains([chain(True, True, False), chain(True, True, True, True, True), chain(False)])
    assert summary["success_in_a_row"] == {"1": 2 / 3, "2": 2 / 3, "3": 1 / 3, "4": 1 / 3, "5": 1 / 3}
    assert summary["average_length"] == pytest.approx(7 / 3)
    assert summary["per_task"]["t0"] == {"attempts": 3, "successes": 2, "success_rate": 0.6667}
    assert summary["per_task"]["t2"]["attempts"] == 2
    table = markdown({"oracle-language": summary})
    assert "| oracle-language | 3 | 0.67 | 0.67 | 0.33 | 0.33 | 0.33 | 2.33 |" in table


def test_config_names_bad_values():
    with pytest.raises(ValueError, match="361"):
        ChainEvalConfig(max_steps=361)
    with pytest.raises(ValueError, match="0"):
        ChainEvalConfig(chains=0)
    with pytest.raises(ValueError, match="'verbatim'"):
        ChainEvalConfig(instructions="verbatim")
    assert ChainEvalConfig(seed=2).seed_for(7) == 200_007
    assert ChainEvalConfig(instructions="paraphrase").split == "eval"


def test_methods_and_checkpoints_are_checked_before_running(tmp_path):
    with pytest.raises(ValueError, match="'frozen-llm'"):
        evaluate_chains(ChainEvalConfig(chains=1), ["frozen-llm"], tmp_path)
    with pytest.raises(FileNotFoundError, match="policy"):
        evaluate_chains(ChainEvalConfig(chains=1), ["oracle-language"], tmp_path)


def test_json_workers_give_the_same_chains_as_one_process(tmp_path):
    import torch

    from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
    from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel

    torch.manual_seed(0)
    PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=384)).save_pretrained(tmp_path / "policy")
    one = evaluate_chains(ChainEvalConfig(chains=2, max_steps=3, workers=1), ["oracle-language"], tmp_path,
                          progress=lambda s: None)
    said = []
    two = evaluate_chains(ChainEvalConfig(chains=2, max_steps=3, workers=2), ["oracle-language"], tmp_path,
                          progress=said.append)
    assert json.dumps(one["chains_detail"]) == json.dumps(two["chains_detail"])
    assert [m for m in said if "/2 chains, " in m][-1].startswith("oracle-language: 2/2 chains, ")
    assert one["oracle-language"]["chains"] == 2 and one["config"]["max_steps"] == 3


def test_cli_routes_panda_chains_and_names_what_is_missing(tmp_path, capsys):
    from lcb_ros.cli import main

    assert main(["eval", "--robot", "panda", "--chains", "2", "--methods", "oracle-language",
                 "--checkpoint", str(tmp_path)]) == 2
    assert f"{tmp_path}/policy/config.json" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="--chains 3 needs --robot panda"):
        main(["eval", "--chains", "3"])
