"""LCB training on toy demonstrations written with the real dataset writer, a tiny policy and a
tiny Llama with the real tokenizer: loss terms, end-to-end run + resume, the language baseline,
DDP on two gloo processes."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conftest_planner import make_tiny_llm_dir

TINY_PLANNER = {"vision_channels": [8, 8], "image_grid": [1, 2], "image_width": 32, "image_height": 24,
                "lora_r": 4, "lora_alpha": 8, "max_new_tokens": 8}
INSTRUCTIONS = ["push the red moon to the blue cube", "move the green star to the top left corner",
                "slide the yellow pentagon slightly up", "put the blue cube next to the red moon"]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    root = tmp_path_factory.mktemp("lcb_train")
    os.environ["LCB_CACHE"] = str(root / "cache")   # replay answers of the tiny model stay here
    from sim_bridge.dataset import write_episode

    rng = np.random.default_rng(0)
    data = root / "data"
    for seed, text in enumerate(INSTRUCTIONS):
        steps = 6
        color = np.zeros((24, 32, 3), np.uint8)
        color[..., seed % 3] = 60 * (seed + 1)
        record = SimpleNamespace(
            family="block_to_block", seed=seed, instruction=text, success=True, steps=steps, clip_count=0,
            frames=[np.clip(color + rng.integers(0, 20, color.shape), 0, 255).astype(np.uint8) for _ in range(steps)],
            actions=[rng.normal(0, 0.02, 2) for _ in range(steps)],
            effector_xy=[rng.uniform(0.2, 0.5, 2) for _ in range(steps)],
            effector_target_xy=[rng.uniform(0.2, 0.5, 2) for _ in range(steps)],
            low_level_instructions=[text] * steps, stages=["start"] + ["regular"] * (steps - 1),
            low_level_instructions_ordered=[text], task_goal={})
        write_episode(data, record, (32, 24), 4)
    from lcb_ros.policy import PolicyConfig, PolicyModel

    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny(latent_dim=384)).save_pretrained(root / "policy")
    # the tiny random model answers nothing useful, so its replay answers are given as a file
    replay = {"short": {"What is 2 + 2?": "2 + 2 is 4.", "Say hello.": "Hello!"},
              "full": {"Name a colour.": "Blue is a colour."}}
    (root / "replay.json").write_text(json.dumps(replay))
    return {"root": root, "data": str(data), "policy": str(root / "policy"), "replay": str(root / "replay.json"),
            "llm": make_tiny_llm_dir(root / "tiny_llm")}


def _config(w, out, **kw):
    from lcb_ros.training.train_lcb import TrainLCBConfig

    fields = dict(data=(w["data"],), out=str(out), policy=w["policy"], planner={**TINY_PLANNER, "llm": w["llm"]},
                  steps=2, batch_size=4, log_every=1, save_every=2, bf16="off", threads=1, progress=False,
                  replay_prob=0.25, replay_file=w["replay"], warmup_steps=1, head_init_rows=8)
    fields.update(kw)
    return TrainLCBConfig(**fields)


def _setup(w):
    """The pieces run() builds, for direct loss checks on one fixed batch."""
    from lcb_ros.chat_data import ChatDataConfig
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.policy import PolicyModel
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from sim_bridge.dataset import EpisodeDataset

    policy = PolicyModel.from_pretrained(w["policy"]).eval().requires_grad_(False)
    steps = StepDataset(EpisodeDataset(w["data"]), StepDatasetConfig(history_length=2, preload=True),
                        encoder=TextEncoder.load())
    torch.manual_seed(0)
    planner = LCBPlanner.build(PlannerConfig(**{**TINY_PLANNER, "llm": w["llm"]}))
    sampler = PlannerBatchSampler([steps], planner.tokenizer, planner.config,
                                  ChatDataConfig(explain_first_prob=0.0), {}, 0.0, seed=0)
    return policy, planner, sampler


def test_each_loss_term_decreases_on_a_fixed_batch(workdir):
    from lcb_ros.training.lcb_batches import POLICY_KEYS
    from lcb_ros.training.losses import alignment_loss, clip_loss, policy_loss

    policy, planner, sampler = _setup(workdir)
    batch = sampler.sample(0, 6)
    assert batch["acts"].all() and len(set(batch["target_ids"].tolist())) >= 2
    pb = {k: batch["policy"][k] for k in POLICY_KEYS if k in batch["policy"]}
    before = {n: p.detach().clone() for n, p in policy.named_parameters()}

    def term(name):
        labels = batch["labels"] if name == "lm" else None
        r = planner(batch["input_ids"], batch["attention_mask"], batch["images"], labels, need_logits=name == "lm")
        if name == "lm":
            return r["lm_loss"]
        if name == "clip":
            return clip_loss(r["z_act"], pb["latent"], batch["target_ids"], 0.07)
        if name == "align":
            return alignment_loss(r["z_act"], pb["latent"], policy.latent_std)
        return policy_loss(policy, pb, r["z_act"])[0]

    for name in ("lm", "clip", "align", "policy"):
        opt = torch.optim.AdamW(planner.trainable_parameters(), lr=3e-3)
        first = float(term(name).detach())
        for _ in range(5):
            loss = term(name)
            opt.zero_grad()
            loss.backward()
            opt.step()
        assert float(term(name).detach()) < first, name
    # the frozen policy did not move: its loss only trained the planner side
    assert all(torch.equal(p, before[n]) for n, p in policy.named_parameters())


def test_train_lcb_end_to_end_resume_and_load(workdir, tmp_path):
    from lcb_ros.planner.inference import Planner
    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "run"
    metrics = train_lcb(_config(workdir, out, steps=2))   # no max_minutes: its time is recorded all the same
    assert {"lm", "clip", "align", "policy", "z_top1"} <= set(metrics)
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [m["step"] for m in log] == [0, 1, 2, 2]   # warm start, two steps, the closing refit
    assert log[0]["head_init"] == "ridge" and log[0]["rows"] == 8 and log[0]["instructions"] >= 2
    assert log[-1]["head_refit"] and metrics["head_refit_error"] == log[-1]["error_after"]
    # the per-group norms say where the clipped total came from: they partition it
    groups = log[1]["grad_norm_groups"]
    assert set(groups) == {"lora", "act_row", "side", "act_head"} and groups["lora"] > 0
    assert np.sqrt(sum(v ** 2 for v in groups.values())) == pytest.approx(log[1]["grad_norm"], rel=1e-4)
    spent = json.loads((out / "train_state" / "state.json").read_text())["seconds"]
    assert spent > 0
    # a resumed run (it keeps its head) counts the first session's time against max_minutes: with half
    # of it as the budget it makes one step, already at the schedule's floor, and stops
    cfg = _config(workdir, out, steps=6, resume=True, head_refit=False, max_minutes=spent / 120)
    train_lcb(cfg)
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert [m["step"] for m in log] == [0, 1, 2, 2, 3]
    assert log[-1]["lr"] == pytest.approx(0.1 * cfg.lr)
    state = json.loads((out / "train_state" / "state.json").read_text())
    assert state["step"] == 3 and state["seconds"] > spent
    planner = Planner.from_pretrained(out / "planner")
    r = planner.plan(np.zeros((24, 32, 3), np.uint8), [{"role": "user", "content": "Can you push the red moon?"}])
    assert isinstance(r.text, str) and (r.z_act is None or r.z_act.shape == (384,))


def test_sigterm_saves_the_step_in_flight_and_resume_finishes_the_run(workdir, tmp_path):
    """A closed session (SIGTERM) or Ctrl-C stops after the current step with it saved, whatever
    --save-every says; the run is not finished (no closing refit), and --resume completes it."""
    import signal
    import time
    from dataclasses import asdict

    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "stopped"
    fields = asdict(_config(workdir, out, steps=100000, save_every=100000))
    script = ("import json, sys; from lcb_ros.training.train_lcb import TrainLCBConfig, train_lcb; "
              "print('METRICS', json.dumps(train_lcb(TrainLCBConfig(**json.loads(sys.argv[1])))))")
    child = subprocess.Popen([sys.executable, "-c", script, json.dumps(fields)], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "LCB_CACHE": str(workdir["root"] / "cache")})
    log = out / "log.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and child.poll() is None:
        if log.is_file() and any(json.loads(line)["step"] >= 2 for line in log.read_text().splitlines()):
            break
        time.sleep(0.2)
    child.send_signal(signal.SIGTERM)
    stdout, _ = child.communicate(timeout=120)
    assert child.returncode == 0, stdout
    metrics = json.loads(stdout.split("METRICS", 1)[1])
    stopped = metrics["stopped_at_step"]
    assert metrics["stopped_by"] == "SIGTERM" and 2 <= stopped < 100000
    state = json.loads((out / "train_state" / "state.json").read_text())
    assert state["step"] == stopped
    assert not any("head_refit" in json.loads(line) for line in log.read_text().splitlines())
    assert json.loads((out / "planner" / "training.json").read_text())["finished"] is False
    done = train_lcb(_config(workdir, out, steps=stopped + 1, resume=True))
    assert "stopped_by" not in done and "head_refit_error" in done
    assert json.loads((out / "train_state" / "state.json").read_text())["step"] == stopped + 1
    assert json.loads((out / "planner" / "training.json").read_text())["finished"] is True


def test_joint_phase_unfreezes_the_policy(workdir, tmp_path):
    from lcb_ros.policy import PolicyModel
    from lcb_ros.training.train_lcb import train_lcb

    out = tmp_path / "joint"
    train_lcb(_config(workdir, out, steps=1, joint_steps=2, replay_prob=0.0))
    before = PolicyModel.from_pretrained(workdir["policy"]).state_dict()
    after = PolicyModel.from_pretrained(out / "policy").state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before if k.endswith("weight"))


def test_language_planner_replies_with_the_instruction(workdir, tmp_path):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.training.lcb_batches import as_language_sample
    from lcb_ros.training.train_lcb import TrainLCBConfig, train_lcb
    from lcb_ros.chat_data import ChatSample

    s = as_language_sample(ChatSample([{"role": "user", "content": "Can you push the red moon?"},
                                       {"role": "assistant", "content": "Sure, <ACT>."}], "short", "question",
                                      "push the red moon"))
    assert s.conversation[-1]["content"] == "push the red moon." and not s.actionable
    # chat answers stay answers: a board question is not turned into "The task is complete."
    import random

    from lcb_ros.chat_data import partner_question_sample, scene_question_sample
    from sim_bridge.constants import CORNERS
    names = ("red moon", "red pentagon", "blue moon", "blue cube")   # one block beside each corner
    blocks = {n: (x + (0.05 if x < 0.4 else -0.05), y * 0.8) for n, (x, y) in zip(names, CORNERS.values())}
    for question in (scene_question_sample(blocks, random.Random(0)), partner_question_sample(blocks, random.Random(0))):
        assert as_language_sample(question).conversation == question.conversation
    out = tmp_path / "lang"
    train_lcb(_config(workdir, out, interface="language", lambda_policy=0.0, lambda_clip=0.0, lambda_align=0.0, steps=1, save_every=1))
    assert PlannerConfig.load(out / "planner" / "config.json").interface == "language"
    with pytest.raises(ValueError, match="lambda_policy=1.0"):
        TrainLCBConfig(data=(workdir["data"],), interface="language")


def test_language_baseline_rows_keep_the_previous_step_its_inference_sends(workdir):
    """Short-mode LCB rows drop a re-plan's previous step (a short reply states none), but the
    baseline is always asked with its previous instruction, so its rows keep it at any short_prob."""
    import random
    from types import SimpleNamespace

    from lcb_ros.chat_data import ChatDataConfig, request_message
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler, as_language_sample
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from sim_bridge.dataset import EpisodeDataset

    steps = StepDataset(EpisodeDataset(workdir["data"]), StepDatasetConfig(history_length=2, preload=True),
                        encoder=TextEncoder.load())
    first, second = "push the red moon to the top left corner", "push the blue cube to the top right corner"
    sort = SimpleNamespace(family="sort", instruction="sort the blocks by color into corners",
                           low_level_instructions=[first, first, second], stages=["start", "regular", "transition"])
    for interface, previous in (("language", first), ("act", None)):
        config = PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"], "interface": interface})
        sampler = PlannerBatchSampler([steps], None, config, ChatDataConfig(short_prob=1.0, replan_every=1), {}, 0.0,
                                      seed=0)
        sample, _ = sampler.step_sample(sort, 2, random.Random(0), sampler.chat_config)
        if interface == "language":
            sample = as_language_sample(sample)
            assert sample.conversation[-1]["content"] == second + "."
        assert sample.conversation[0]["content"] == request_message("sort", sort.instruction, previous_step=previous)


def test_a_trained_head_keeps_its_fit_through_the_first_steps(workdir, tmp_path):
    """A planner continued with --init keeps its z_ACT head (Adam moves each weight by about lr per
    step, and a ridge-fit head's weights are ~1e-3 or less): only the head's own small lr reaches it."""
    from safetensors.torch import load_file

    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.training.train_lcb import TRAINED_HEAD_LR, train_lcb

    torch.manual_seed(0)
    LCBPlanner.build(PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"]})).save_pretrained(tmp_path / "init")
    before = load_file(str(tmp_path / "init" / "planner.safetensors"))
    moved = {}
    for name, kw in (("default", {}), ("vision_lr", {"lr_act_head": 0.05})):
        out = tmp_path / name
        train_lcb(_config(workdir, out, init=str(tmp_path / "init"), head_init="none", head_refit=False,
                          lr_vision=0.05, steps=2, **kw))
        after = load_file(str(out / "planner" / "planner.safetensors"))
        moved[name] = {part: max(float((after[k] - before[k]).abs().max()) for k in before if k.startswith(part))
                       for part in ("act_head.", "projector.")}
        record = json.loads((out / "planner" / "training.json").read_text())
        assert record["lr_act_head"] == (TRAINED_HEAD_LR if name == "default" else 0.05)
    assert moved["default"]["act_head."] <= 2.5 * TRAINED_HEAD_LR      # two Adam steps of at most ~lr each
    assert moved["default"]["projector."] > 1e-2                         # while the rest trained at lr_vision
    assert moved["vision_lr"]["act_head."] > 1e-2


def test_act_head_lr_default_follows_where_the_head_starts(workdir):
    from lcb_ros.training.train_lcb import TRAINED_HEAD_LR, TrainLCBConfig

    base = dict(data=(workdir["data"],), lr_vision=2e-3)
    assert TrainLCBConfig(**base).act_head_lr() == TRAINED_HEAD_LR                       # ridge warm start
    assert TrainLCBConfig(**base, head_init="none", init="some/planner").act_head_lr() == TRAINED_HEAD_LR
    assert TrainLCBConfig(**base, head_init="none").act_head_lr() == 2e-3                # a fresh head learns
    assert TrainLCBConfig(**base, lr_act_head=3e-4).act_head_lr() == 3e-4
    with pytest.raises(ValueError, match="-1"):
        TrainLCBConfig(**base, lr_act_head=-1.0)


def test_bad_config_names_the_value(workdir):
    from lcb_ros.training.train_lcb import TrainLCBConfig

    with pytest.raises(ValueError, match="'/nonexistent'"):
        TrainLCBConfig(data=("/nonexistent",))
    with pytest.raises(ValueError, match="-1"):
        TrainLCBConfig(data=(workdir["data"],), lambda_clip=-1)


def _ddp_worker(rank, workdir, out, port):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE="2",
                      LOCAL_RANK=str(rank), LCB_CACHE=str(workdir["root"] / "cache"))
    from lcb_ros.training.train_lcb import train_lcb

    # max_minutes: the ranks agree on the elapsed time each step (an all-reduce), so they stop together
    metrics = train_lcb(_config(workdir, out, steps=2, replay_prob=0.0, device="cpu", max_minutes=60))
    (out.parent / f"rank{rank}.json").write_text(json.dumps(metrics))
    torch.distributed.destroy_process_group()


def test_sampler_replaces_rows_with_questions_about_their_own_board(workdir, tmp_path):
    import re

    from lcb_ros.chat_data import ChatDataConfig
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
    from sim_bridge.constants import BLOCKS_8
    from sim_bridge.dataset import EpisodeDataset, generate

    generate(tmp_path / "data", ["block_to_block"], 1, 11, workers=1, image_size=(64, 36), progress=False,
             routes="named")
    steps = StepDataset(EpisodeDataset(tmp_path / "data"), StepDatasetConfig(history_length=2, preload=True),
                        encoder=TextEncoder.load())
    planner = LCBPlanner.build(PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"], "image_height": 18}))
    sampler = PlannerBatchSampler([steps], planner.tokenizer, planner.config,
                                  ChatDataConfig(partner_question_prob=1.0), {}, 0.0, seed=0)
    batch = sampler.sample(0, 6)
    assert batch["forms"] == ["partner_question"] * 6 and not batch["acts"].any()
    on_board = {n for n, (x, _) in zip(BLOCKS_8, steps.episodes[0].blocks_xy[0]) if x == x}   # NaN = absent
    assert len(on_board) == 8
    for ids, labels in zip(batch["input_ids"], batch["labels"]):
        text = planner.tokenizer.decode(ids[labels != -100], skip_special_tokens=True)
        partner, attribute, block = re.search(r"The (.+) has the same (color|shape) as the (.+)\.", text).groups()
        assert {partner, block} <= on_board and partner != block
        part = 0 if attribute == "color" else 1
        assert partner.split()[part] == block.split()[part]
    # off, no row is replaced
    plain = PlannerBatchSampler([steps], planner.tokenizer, planner.config, ChatDataConfig(), {}, 0.0, seed=0)
    assert "partner_question" not in plain.sample(0, 6)["forms"]
    # shuffling the scene text's partners needs a planner that writes them
    with pytest.raises(ValueError, match="scene_partners=False"):
        PlannerBatchSampler([steps], planner.tokenizer, planner.config, ChatDataConfig(shuffle_partners=True),
                            {}, 0.0, seed=0)


def test_lr_schedule_anneals_over_the_step_or_time_budget():
    from lcb_ros.training.train_lcb import _lr_factor

    assert _lr_factor(0, 100, 10) == pytest.approx(0.1)            # warm-up
    assert _lr_factor(10, 100, 10) == pytest.approx(1.0)
    assert _lr_factor(99, 100, 10) == pytest.approx(0.1, abs=1e-3)
    # a tenth of the steps but all of max_minutes spent: at the floor already
    assert _lr_factor(19, 100, 10, time_used=1.0) == pytest.approx(0.1)
    assert _lr_factor(55, 100, 10, time_used=0.2) == _lr_factor(55, 100, 10)   # the further budget counts


def test_ddp_two_gloo_processes_stay_in_sync(workdir, tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(workdir, tmp_path / "ddp", port), nprocs=2, join=True)
    r0, r1 = (json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1))
    # different batches per rank, identical weights after each averaged step
    assert r0["trainable_checksum"] == r1["trainable_checksum"]
    assert r0["lm"] != r1["lm"]
    assert json.loads((tmp_path / "ddp" / "planner" / "training.json").read_text())["world_size"] == 2


def test_registration_imports_nothing_heavy():
    code = ("import argparse, sys; from lcb_ros.training.train_lcb import register_commands; "
            "p = argparse.ArgumentParser(); register_commands(p.add_subparsers()); "
            "assert not {'torch', 'transformers'} & set(sys.modules), sorted(sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_reply_exact_counts_a_form_right_only_when_its_whole_reply_is():
    from lcb_ros.training.lcb_loop import reply_exact_by_form

    exact = torch.tensor([True, False, True])                            # row 1 got a reply token wrong
    out = reply_exact_by_form(exact, ["scene_question", "scene_question", "reasoning"],
                              ("scene_question", "reasoning", "replay"))
    assert out == {"exact_scene_question": 0.5, "exact_reasoning": 1.0}


def test_long_horizon_exactness_counts_only_replies_that_state_the_step():
    """A short long-horizon reply ("Sure, <ACT>.") is right whatever the frame, so it must not
    count toward exact_long_horizon:<stage>:full, the log's measure of whether the steps are learnt."""
    from lcb_ros.training.lcb_loop import EXACT_FORMS, _exact_forms

    batch = {"forms": ["long_horizon:transition", "long_horizon:transition", "reasoning"],
             "modes": ["full", "short", "full"]}
    assert _exact_forms(batch) == ["long_horizon:transition:full", "long_horizon:transition:short", "reasoning"]
    assert "long_horizon:transition:full" in EXACT_FORMS and "long_horizon:transition:short" not in EXACT_FORMS


def test_sampler_drops_and_counts_rows_longer_than_max_prompt_tokens(workdir):
    """One over-long row (a prompt option made it longer than the limit) is dropped from its batch
    and counted, not raised: the other rows, their policy rows and their order are kept."""
    from dataclasses import replace

    _, planner, sampler = _setup(workdir)
    full = sampler.sample(3, 8)
    lengths = full["attention_mask"].sum(1).tolist()
    limit = sorted(lengths)[len(lengths) // 2]
    assert min(lengths) <= limit < max(lengths)
    short = type(sampler)(sampler.parts, sampler.tokenizer, replace(planner.config, max_prompt_tokens=limit),
                          sampler.chat_config, {}, 0.0, seed=0)
    batch = short.sample(3, 8)
    kept = [i for i, n in enumerate(lengths) if n <= limit]
    assert sorted(short.too_long) == sorted(n for n in lengths if n > limit)
    assert batch["forms"] == [full["forms"][i] for i in kept]
    for row, i in enumerate(kept):
        n = lengths[i]
        assert torch.equal(batch["input_ids"][row, :n], full["input_ids"][i, :n])
    assert torch.equal(batch["policy"]["latent"], full["policy"]["latent"][kept])
    assert torch.equal(batch["images"], full["images"][kept])
    tiny = type(sampler)(sampler.parts, sampler.tokenizer, replace(planner.config, max_prompt_tokens=min(lengths) - 1),
                         sampler.chat_config, {}, 0.0, seed=0)
    with pytest.raises(ValueError, match=f"every row of the batch is longer than max_prompt_tokens={min(lengths) - 1}"):
        tiny.sample(3, 8)


def test_a_directory_given_twice_is_loaded_once_and_still_weighted_twice(workdir, tmp_path):
    import shutil
    from pathlib import Path

    from lcb_ros.planner import PlannerConfig
    from lcb_ros.text_encoder import TextEncoder
    from lcb_ros.training.lcb_batches import PlannerBatchSampler, layout_for
    from lcb_ros.chat_data import ChatDataConfig

    other = tmp_path / "other"
    shutil.copytree(workdir["data"], other)
    again = str(Path(workdir["data"]).parent / "." / "data")   # the same directory, spelt otherwise
    parts = layout_for("pushing").step_datasets([workdir["data"], str(other), again], None, TextEncoder.load())
    assert parts[0] is parts[2] and parts[1] is not parts[0]   # one copy of the frames in memory
    sampler = PlannerBatchSampler(parts, None, PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"]}),
                                  ChatDataConfig(), {}, 0.0, seed=0)
    assert list(sampler.sizes) == [len(parts[0])] * 3   # drawn by steps: the repeated one two thirds of the time
