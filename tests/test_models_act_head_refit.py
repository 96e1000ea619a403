"""`lcb train act-head`: only the z_ACT head of a trained planner is fit again."""
from __future__ import annotations

import json

import pytest
import torch

from test_models_train_lcb import TINY_PLANNER, workdir  # noqa: F401  (module fixture)


@pytest.fixture(scope="module")
def saved_planner(workdir, tmp_path_factory):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner

    path = tmp_path_factory.mktemp("planner_in")
    torch.manual_seed(0)
    LCBPlanner.build(PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"]})).save_pretrained(path)
    return path


def _config(workdir, planner, out, **kw):
    from lcb_ros.training.refit_act_head import RefitActHeadConfig

    return RefitActHeadConfig(**{"planner": str(planner), "data": (workdir["data"],), "out": str(out),
                                 "policy": workdir["policy"], "rows": 12, "batch_size": 4, "threads": 1, **kw})


def test_only_the_head_changes_and_the_refit_planner_loads(workdir, saved_planner, tmp_path):
    from safetensors.torch import load_file

    from lcb_ros.planner.inference import Planner
    from lcb_ros.training.refit_act_head import refit_act_head

    summary = refit_act_head(_config(workdir, saved_planner, tmp_path / "out"))
    old, new = load_file(saved_planner / "planner.safetensors"), load_file(tmp_path / "out" / "planner.safetensors")
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed == {"act_head.weight", "act_head.bias"} and set(old) == set(new)
    adapter_in, adapter_out = (load_file(p / "adapter" / "adapter_model.safetensors")
                               for p in (saved_planner, tmp_path / "out"))
    assert all(torch.equal(adapter_in[k], adapter_out[k]) for k in adapter_in)
    recorded = json.loads((tmp_path / "out" / "head_fit.json").read_text())
    assert recorded["rows"] == summary["rows"] == 12 and "choice_agreement_after" in recorded
    loaded = Planner.from_pretrained(tmp_path / "out")
    assert torch.equal(loaded.model.act_head.weight.detach(), new["act_head.weight"])


def test_slot_weight_zero_is_the_plain_ridge_and_bad_settings_name_the_value(workdir, saved_planner, tmp_path):
    from lcb_ros.training.refit_act_head import refit_act_head

    plain = refit_act_head(_config(workdir, saved_planner, tmp_path / "plain", slot_weight=0.0))
    assert "choice_agreement_after" not in plain and plain["rows"] == 12
    with pytest.raises(ValueError, match="input planner"):
        _config(workdir, saved_planner, saved_planner)
    with pytest.raises(ValueError, match="-1.0"):
        _config(workdir, saved_planner, tmp_path / "x", slot_weight=-1.0)
    with pytest.raises(ValueError, match="'nowhere'"):
        _config(workdir, "nowhere", tmp_path / "x")


class _RecordingPlanner:
    """A stand-in for the inference Planner that records what it is asked; its second reply has no
    <ACT> (a planner that answers instead of acting)."""

    def __init__(self):
        self.asked = []

    def plan(self, image, conversation, mode="short"):
        import numpy as np

        from lcb_ros.planner.inference import PlanResult

        self.asked.append((image.shape, conversation, mode))
        n = len(self.asked)
        state = None if n == 2 else np.full(6, float(n), np.float32)
        return PlanResult("Sure <ACT>", None if state is None else np.zeros(4, np.float32), {}, [], state)


def test_episode_states_are_lcb_evals_requests_on_each_first_frame():
    import numpy as np

    from lcb_ros.chat_data import request_message
    from lcb_ros.evaluation.loop import EvalConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.episode_states import collect_episode_states
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    families, encoder, planner = ("block_to_block", "separate"), TextEncoder.load(), _RecordingPlanner()
    states = collect_episode_states(planner, encoder, families, episodes=2, seed=11)
    cfg, env = EvalConfig(families=families, episodes=2, seed=11), PushingEnv(PushingEnvConfig(num_blocks=8))
    try:
        expected = []
        for f in families:
            for i in range(2):
                obs = env.reset(seed=cfg.seed_for(f, i), family=f)
                expected.append((f, request_message(f, env.task_info.instruction, None), obs.low_level_instruction))
    finally:
        env.close()
    assert [c for _, c, _ in planner.asked] == [[{"role": "user", "content": r}] for _, r, _ in expected]
    assert {m for _, _, m in planner.asked} == {"short"} and planner.asked[0][0] == (180, 320, 3)
    kept = [e for k, e in enumerate(expected) if k != 1]          # the second episode's reply had no <ACT>
    assert states["skipped"] == 1 and states["families"] == [f for f, _, _ in kept]
    np.testing.assert_array_equal(states["hidden"][:, 0].numpy(), [1.0, 3.0, 4.0])
    np.testing.assert_allclose(states["targets"].numpy(), np.stack([encoder.encode_one(t) for _, _, t in kept]))
    full = _RecordingPlanner()
    collect_episode_states(full, encoder, ("separate",), episodes=3, seed=11, mode="full")
    assert {m for _, _, m in full.asked} == {"full"}      # the reasoning reply lcb eval --planner-mode full reads
    assert states["paraphrased"] == [False] * 3


def test_episode_states_with_paraphrase_share_ask_training_paraphrases_as_written():
    import random

    from lcb_ros.request_phrasings import slots, train_paraphrase_templates
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.episode_states import collect_episode_states

    planner, encoder = _RecordingPlanner(), TextEncoder.load()
    states = collect_episode_states(planner, encoder, ("separate", "block_to_block"), episodes=3, seed=11,
                                    paraphrase_share=1.0)
    assert states["paraphrased"] == [True] * 5                   # the second episode's reply had no <ACT>
    from lcb_ros.evaluation.loop import EvalConfig
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    cfg, env = EvalConfig(families=("separate", "block_to_block"), episodes=3, seed=11), PushingEnv(PushingEnvConfig())
    rng, expected, targets = random.Random(11), [], []
    try:
        for f in cfg.families:
            for i in range(3):
                obs = env.reset(seed=cfg.seed_for(f, i), family=f)
                rng.random()
                expected.append(rng.choice(train_paraphrase_templates()[f]).format(**slots(env.task_info)))
                targets.append(obs.low_level_instruction)
    finally:
        env.close()
    assert [c[0]["content"] for _, c, _ in planner.asked] == expected
    kept = [t for k, t in enumerate(targets) if k != 1]
    assert torch.allclose(states["targets"], torch.stack([torch.as_tensor(encoder.encode_one(t)) for t in kept]))
    with pytest.raises(ValueError, match="1.5"):
        collect_episode_states(planner, encoder, ("separate",), episodes=3, seed=11, paraphrase_share=1.5)


def test_episode_states_without_any_act_reply_name_the_count():
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.episode_states import collect_episode_states

    class Answering(_RecordingPlanner):
        def plan(self, image, conversation, mode="short"):
            from lcb_ros.planner.inference import PlanResult
            return PlanResult("The board has eight blocks.", None)

    with pytest.raises(ValueError, match="only 0 of 2 episodes"):
        collect_episode_states(Answering(), TextEncoder.load(), ("separate",), episodes=2, seed=11)


def test_refining_on_episode_states_changes_only_the_head_and_holds_out_instructions(workdir, saved_planner):
    import torch.nn.functional as F

    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.policy import PolicyModel
    from lcb_ros.training.episode_states import refine_head_on_states

    planner = LCBPlanner.from_pretrained(saved_planner)
    policy = PolicyModel.from_pretrained(workdir["policy"]).eval().requires_grad_(False)
    hidden_size = planner.act_head.in_features
    gen = torch.Generator().manual_seed(0)
    # 10 instructions, 4 boards each: the state is the instruction's plus a little board noise
    base, goal = torch.randn(10, hidden_size, generator=gen), F.normalize(torch.randn(10, 384, generator=gen), dim=-1)
    which = torch.arange(40) % 10
    states = {"hidden": base[which] + 0.05 * torch.randn(40, hidden_size, generator=gen), "targets": goal[which],
              "families": ["block_next_to_block" if k < 3 else "separate" for k in which.tolist()],
              "paraphrased": [k >= 20 for k in range(40)], "skipped": 0}   # every instruction asked both ways
    before = {k: v.clone() for k, v in planner.state_dict().items()}
    log = refine_head_on_states(planner, states, policy, slot_weight=1.0, seed=0)
    changed = {k for k, v in planner.state_dict().items() if not torch.equal(v, before[k])}
    assert changed == {"act_head.weight", "act_head.bias"}
    assert log["rows"] == 40 and log["instructions"] == 10 and log["heldout_instructions"] == 2
    assert log["after_error_fitted"] < log["before_error_fitted"]
    assert {"before_error_heldout", "after_error_next_to", "after_error_heldout_paraphrased",
            "choice_agreement_after"} <= set(log)


def test_rows_from_episodes_needs_no_data_and_bad_choices_name_the_value(workdir, saved_planner, tmp_path):
    from lcb_ros.training.refit_act_head import RefitActHeadConfig, _families
    from sim_bridge.constants import LT5

    cfg = RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="episodes",
                             families=("separate",), episodes=3)
    assert cfg.families == ("separate",) and cfg.data == ()
    assert RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"),
                              rows_from="episodes").families == tuple(LT5)
    with pytest.raises(ValueError, match="'frames'"):
        RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="frames")
    with pytest.raises(ValueError, match="'flying'"):
        RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="episodes",
                           families=("flying",))
    with pytest.raises(ValueError, match="'fast'"):
        RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="episodes",
                           planner_mode="fast")
    with pytest.raises(ValueError, match="2.0"):
        RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="episodes",
                           paraphrase_share=2.0)
    with pytest.raises(ValueError, match="'reasoning'"):   # no training paraphrases for it
        RefitActHeadConfig(planner=str(saved_planner), out=str(tmp_path / "o"), rows_from="episodes",
                           families=("separate", "reasoning"), paraphrase_share=0.5)
    assert _families("lt5,sort") == (*LT5, "sort")
