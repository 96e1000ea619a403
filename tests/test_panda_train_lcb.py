"""`lcb train lcb --robot panda`: the planner trained against the frozen 7-DoF policy on Panda
demonstrations (a tiny dataset written with the real writer, a tiny PandaPolicyModel, a tiny Llama
with the real tokenizer). Batches carry the policy's layout and the static camera; the policy term
is the Panda policy's own loss with z_ACT; a run logs every term, saves a planner that the
runtime loads and that `lcb eval --robot panda --methods lcb` runs with; bad settings are named."""
from __future__ import annotations

import json
import os
import random
import shutil

import numpy as np
import pytest
import torch

from conftest_planner import make_tiny_llm_dir

TASKS = ("open_drawer", "turn_on_led", "lift_red_block", "move_slider_left")
TINY_PLANNER = {"vision_channels": [8, 8], "image_grid": [1, 2], "image_width": 25, "image_height": 25,
                "lora_r": 4, "lora_alpha": 8, "max_new_tokens": 4}
TERMS = ("lm", "clip", "align", "policy")


def _policy(path, seed):
    from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
    from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel

    torch.manual_seed(seed)
    PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=384, static_size=25, gripper_size=21)).save_pretrained(path)
    return str(path)


@pytest.fixture(scope="module")
def w(tmp_path_factory):
    from sim_bridge.panda.dataset import write_episode
    from sim_bridge.panda.oracle import PandaEpisodeRecord
    from sim_bridge.panda.phrasings import phrasings

    root = tmp_path_factory.mktemp("panda_lcb")
    os.environ["LCB_CACHE"] = str(root / "cache")
    rng = np.random.default_rng(0)
    for i, task in enumerate(TASKS):
        steps = 5
        rec = PandaEpisodeRecord(task, i, phrasings(task, "train")[0], success=True, steps=steps)
        rec.static = [rng.integers(0, 256, (200, 200, 3), dtype=np.uint8) for _ in range(steps)]
        rec.gripper = [rng.integers(0, 256, (84, 84, 3), dtype=np.uint8) for _ in range(steps)]
        rec.proprio = [rng.normal(size=15).astype(np.float32) for _ in range(steps)]
        rec.actions = [np.r_[rng.uniform(-1, 1, 6), [1.0 if t % 2 else -1.0]].astype(np.float32)
                       for t in range(steps)]
        rec.stages = ["start"] + ["regular"] * (steps - 1)
        write_episode(root / "data", rec, static_size=100, gripper_size=84)
    (root / "replay.json").write_text(json.dumps({"short": {"Say hello.": "Hello!"}, "full": {"Name a colour.": "Blue."}}))
    return {"root": root, "data": str(root / "data"), "policy": _policy(root / "policy", 0),
            "replay": str(root / "replay.json"), "llm": make_tiny_llm_dir(root / "tiny_llm")}


def _config(w, out, **kw):
    from lcb_ros.training.train_lcb import TrainLCBConfig

    fields = dict(data=(w["data"],), out=str(out), robot="panda", policy=w["policy"],
                  planner={**TINY_PLANNER, "llm": w["llm"]}, steps=2, batch_size=4, log_every=1, save_every=2,
                  bf16="off", threads=1, progress=False, replay_prob=0.25, replay_file=w["replay"], warmup_steps=1,
                  head_init_rows=8)
    fields.update(kw)
    return TrainLCBConfig(**fields)


@pytest.fixture(scope="module")
def parts(w):
    """What run() builds for robot=panda: layout, frozen policy, step data, planner, sampler."""
    from lcb_ros.chat_data import ChatDataConfig
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler, layout_for

    layout = layout_for("panda")
    policy = layout.load_policy(w["policy"]).eval().requires_grad_(False)
    encoder = TextEncoder.load()
    steps = layout.step_datasets([w["data"]], policy, encoder)
    torch.manual_seed(0)
    planner = LCBPlanner.build(PlannerConfig(**{**layout.planner_defaults, **TINY_PLANNER, "llm": w["llm"]}))
    layout.check(steps, planner.config)
    sampler = PlannerBatchSampler(steps, planner.tokenizer, planner.config, ChatDataConfig(), {}, 0.0, seed=0,
                                  step_sample=layout.step_sample)
    return {"layout": layout, "policy": policy, "encoder": encoder, "steps": steps[0], "planner": planner,
            "sampler": sampler}


def test_batches_pair_each_conversation_with_its_step_and_the_static_camera(parts):
    from lcb_ros.image_ops import resize_rgb

    ds, forms = parts["steps"], set()
    for step in range(6):
        batch = parts["sampler"].sample(step, 12)
        pb = batch["policy"]
        assert pb["rgb_static"].shape == (12, 25, 25, 3) and pb["rgb_gripper"].shape == (12, 21, 21, 3)
        for i, (form, e, t) in enumerate(zip(batch["forms"], pb["episode"].tolist(), pb["t"].tolist())):
            ep = ds.episodes[e]
            forms.add(form)
            # the planner's image is the stored static frame through resize_rgb, as Planner.plan does
            expected = resize_rgb(np.asarray(ep.rgb_static[t]), 25, 25).astype(np.float32) / 255.0
            np.testing.assert_allclose(batch["images"][i].permute(1, 2, 0).numpy(), expected, atol=1e-6)
            np.testing.assert_array_equal(pb["action"][i].numpy(), ep.actions[t])
            np.testing.assert_array_equal(pb["proprio"][i].numpy(), ep.proprio[t])
            if batch["acts"][i]:   # the target (CLIP / align / policy latent) is the step's own instruction
                text = ep.low_level_instructions[t]
                np.testing.assert_allclose(pb["latent"][i].numpy(), parts["encoder"].encode([text])[0], atol=1e-6)
            if form in ("long_horizon:start", "long_horizon:transition"):
                assert t == 0, form   # a subtask's request is paired with the subtask's first frame
            if form == "long_horizon:stop":
                assert t == len(ep) - 1 and not batch["acts"][i]
    assert {"question", "explain_first", "rephrased", "long_horizon:start", "long_horizon:transition"} <= forms


def test_the_panda_chat_keeps_the_demonstrated_instruction_in_every_form(parts):
    ep = parts["steps"].episodes[0]
    chat = parts["layout"].step_sample
    for seed in range(40):
        sample, t = chat(ep, 3, random.Random(seed), parts["sampler"].chat_config)
        if sample.target is not None:
            assert sample.target == ep.instruction.rstrip(".")
        if sample.form.startswith("long_horizon"):
            assert sample.meta["tasks"][min(sample.meta["k"], 4)] == ep.family


def test_policy_term_is_the_frozen_panda_policys_own_loss(parts, w, tmp_path):
    from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
    from lcb_ros.training.losses import policy_loss

    layout, policy, planner = parts["layout"], parts["policy"], parts["planner"]
    batch = parts["sampler"].sample(0, 8)
    acts = batch["acts"]
    assert acts.sum() >= 2
    pb = layout.policy_inputs({k: v[acts] for k, v in batch["policy"].items() if k in layout.policy_keys}, policy)
    z = planner(batch["input_ids"], batch["attention_mask"], batch["images"], None)["z_act"][acts]
    before = {n: p.detach().clone() for n, p in policy.named_parameters()}
    loss = policy_loss(policy, pb, z)[0]
    # MSE on the 6 normalised deltas + 0.5 BCE of the gripper, with z_ACT as the language latent
    assert torch.equal(loss, policy({**pb, "latent": z})[0]) and torch.isfinite(loss)
    planner.zero_grad()
    loss.backward()
    assert planner.act_head.weight.grad.abs().sum() > 0   # the gradient reaches the planner through z_ACT
    assert all(not p.requires_grad and p.grad is None and torch.equal(p, before[n])
               for n, p in policy.named_parameters())
    other = PandaPolicyModel.from_pretrained(_policy(tmp_path / "other", 1)).eval()
    assert not torch.allclose(policy_loss(other, pb, z.detach())[0], loss.detach())


def test_train_lcb_panda_runs_logs_every_term_and_the_runtime_uses_the_planner(w, parts, tmp_path):
    from lcb_ros.cli import main
    from lcb_ros.planner.inference import Planner
    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "run"
    metrics = train_lcb(_config(w, out))
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [m["step"] for m in log] == [0, 1, 2, 2]          # ridge head init, two steps, the closing refit
    assert log[0]["head_init"] == "ridge" and log[-1]["head_refit"] and np.isfinite(metrics["head_refit_error"])
    for m in log[1:3]:
        assert all(np.isfinite(m[k]) for k in TERMS) and m["act_rows"] >= 2 and m["policy"] > 0, m
    assert json.loads((out / "planner" / "training.json").read_text())["config"]["robot"] == "panda"
    planner = Planner.from_pretrained(out / "planner")      # what planner_node and the evaluation load
    assert (planner.config.image_width, planner.config.image_height) == (25, 25)
    r = planner.plan(np.zeros((200, 200, 3), np.uint8), [{"role": "user", "content": "Can you open the drawer?"}])
    assert r.z_act is None or r.z_act.shape == (384,)
    batch = parts["sampler"].sample(0, 4)
    with torch.no_grad():
        z = planner.model(batch["input_ids"], batch["attention_mask"], batch["images"], need_logits=False)["z_act"]
    assert z.shape == (4, parts["policy"].latent_dim) and torch.isfinite(z).all()
    ckpt = tmp_path / "ckpt"
    shutil.copytree(w["policy"], ckpt / "policy")
    shutil.copytree(out / "planner", ckpt / "planner")
    assert main(["eval", "--robot", "panda", "--chains", "1", "--methods", "lcb", "--checkpoint", str(ckpt),
                 "--max-steps", "3", "--workers", "1", "--json", str(tmp_path / "eval.json")]) == 0
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["lcb"]["chains"] == 1 and result["chains_detail"]["lcb"][0]["subtasks"][0]["plans"] == 1


def test_joint_phase_trains_and_saves_the_panda_policy(w, tmp_path):
    from lcb_ros.policy.panda_runner import load_runner
    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "joint"
    train_lcb(_config(w, out, steps=1, joint_steps=1, replay_prob=0.0, head_init="none", head_refit=False))
    before = load_runner(w["policy"]).model.state_dict()
    after = load_runner(out / "policy").model.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if k.endswith("weight"))


def test_language_planner_for_the_panda(w, tmp_path):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "lang"
    train_lcb(_config(w, out, interface="language", policy="none", lambda_policy=0.0, lambda_clip=0.0,
                      lambda_align=0.0, steps=1, save_every=1))
    cfg = PlannerConfig.load(out / "planner" / "config.json")
    assert cfg.interface == "language" and cfg.image_width == cfg.image_height == 25


def test_bad_robot_settings_are_named(w, tmp_path):
    import argparse

    from lcb_ros.training.train_lcb import TrainLCBConfig, register_commands, train_lcb

    with pytest.raises(ValueError, match="robot must be 'pushing' or 'panda', got 'kuka'"):
        TrainLCBConfig(data=(w["data"],), robot="kuka")
    with pytest.raises(ValueError, match="32x24"):
        TrainLCBConfig(data=(w["data"],), robot="panda", planner={"image_width": 32, "image_height": 24})
    pushing_policy = tmp_path / "pushing_policy"
    from lcb_ros.policy import PolicyConfig, PolicyModel
    PolicyModel(PolicyConfig.tiny(latent_dim=384)).save_pretrained(pushing_policy)
    with pytest.raises(ValueError, match=f"'{pushing_policy}'"):
        train_lcb(_config(w, tmp_path / "bad", policy=str(pushing_policy)))
    with pytest.raises(ValueError, match="100 px are smaller than the planner's 128x128"):
        train_lcb(_config(w, tmp_path / "big", planner={**TINY_PLANNER, "llm": w["llm"], "image_width": 128,
                                                          "image_height": 128}))
    top = argparse.ArgumentParser()
    register_commands(top.add_subparsers())
    assert top.parse_args(["lcb", "--data", "d", "--out", "o", "--robot", "panda"]).robot == "panda"
    assert top.parse_args(["language-planner", "--data", "d", "--out", "o"]).robot == "pushing"
    with pytest.raises(SystemExit):
        top.parse_args(["lcb", "--data", "d", "--out", "o", "--robot", "kuka"])
