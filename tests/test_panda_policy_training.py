"""`lcb train panda-policy` on a tiny written dataset: frames reduced like the runner does, stats set,
a loadable checkpoint at the end, resume continues the step count, and bad configs are named."""
import argparse
import json

import numpy as np
import pytest
import torch

from lcb_ros.image_ops import resize_rgb
from lcb_ros.policy.panda_runner import load_runner
from lcb_ros.training.train_panda_policy import (PandaStepData, TrainPandaPolicyConfig, reduce_frames,
                                                 register_commands)
from sim_bridge.panda.dataset import PandaEpisodeDataset, write_episode
from sim_bridge.panda.oracle import PandaEpisodeRecord


def write_dataset(root, tasks=("open_drawer", "turn_on_led"), steps=6):
    rng = np.random.default_rng(0)
    for i, task in enumerate(tasks):
        rec = PandaEpisodeRecord(task, i, f"instruction {i}", success=True, steps=steps)
        rec.static = [rng.integers(0, 256, (200, 200, 3), dtype=np.uint8) for _ in range(steps)]
        rec.gripper = [rng.integers(0, 256, (84, 84, 3), dtype=np.uint8) for _ in range(steps)]
        rec.proprio = [rng.normal(size=15).astype(np.float32) for _ in range(steps)]
        rec.actions = [np.r_[rng.uniform(-1, 1, 6), [1.0 if t % 2 else -1.0]].astype(np.float32) for t in range(steps)]
        rec.stages = ["start"] + ["regular"] * (steps - 1)
        write_episode(root, rec, static_size=100, gripper_size=84)
    return root


def test_reduce_frames_matches_the_runners_resize_for_integer_factors():
    frames = np.random.default_rng(1).integers(0, 256, (3, 100, 100, 3), dtype=np.uint8)
    reduced = reduce_frames(frames, 50)
    expected = np.stack([resize_rgb(f, 50, 50) for f in frames])
    assert reduced.shape == (3, 50, 50, 3) and np.abs(reduced.astype(int) - expected).max() <= 1
    assert reduce_frames(frames, 30).shape == (3, 30, 30, 3)


def test_training_writes_a_loadable_checkpoint_and_resumes(tmp_path):
    data = write_dataset(tmp_path / "data")
    out = tmp_path / "run"
    top = argparse.ArgumentParser()
    sub = top.add_subparsers()
    register_commands(sub)
    argv = ["panda-policy", "--data", str(data), "--out", str(out), "--steps", "4", "--log-every", "2",
            "--save-every", "2", "--warmup-steps", "1", "--threads", "1",
            "--set", "static_size=25", "gripper_size=21", "conv_channels=4,8", "num_keypoints=4", "hidden_dim=16"]
    args = top.parse_args(argv)
    assert args.func(args) == 0
    runner = load_runner(out, num_threads=0)
    assert runner.policy_config.static_size == 25 and runner.latent_dim == 384
    assert not torch.all(runner.model.action_std == 1.0)  # normalisation stats were set from the data
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2, 4] and all(np.isfinite(r["loss"]) for r in log)
    args = top.parse_args(argv[:6] + ["6"] + argv[7:] + ["--resume"])
    assert args.func(args) == 0
    assert json.loads((out / "train_state" / "state.json").read_text())["step"] == 6
    # the checkpoint says it was resumed, and what the first command had said
    notes = json.loads((out / "config.json").read_text())["notes"]
    assert notes["steps"] == 6 and notes["resumed_at_step"] == 4 and notes["before_resume"]["steps"] == 4


def test_step_data_batches_follow_the_episodes():
    class Encoder:
        def encode(self, texts):
            return np.eye(len(texts), 8, dtype=np.float32)

    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        ds = PandaEpisodeDataset(write_dataset(tmp))
        data = PandaStepData([ds[i] for i in range(len(ds))], 50, 42, Encoder())
        assert len(data) == 12 and data.unique_instructions == ["instruction 0", "instruction 1"]
        b = data.get_batch([0, 7])
        assert b["rgb_static"].shape == (2, 50, 50, 3) and b["rgb_gripper"].shape == (2, 42, 42, 3)
        np.testing.assert_array_equal(b["latent"].numpy(), np.eye(2, 8, dtype=np.float32))
        np.testing.assert_array_equal(b["action"].numpy(), np.stack([ds[0].actions[0], ds[1].actions[1]]))


def test_bad_config_is_named(tmp_path):
    with pytest.raises(ValueError, match="'/nonexistent'"):
        TrainPandaPolicyConfig(data=("/nonexistent",), out=str(tmp_path))
    with pytest.raises(ValueError, match="-1"):
        TrainPandaPolicyConfig(data=(str(tmp_path),), out=str(tmp_path), steps=-1)
    with pytest.raises(ValueError, match="out"):
        TrainPandaPolicyConfig(data=(str(tmp_path),))


def test_chain_demos_record_each_subtask_from_where_the_last_one_left_off(tmp_path):
    from lcb_ros.training.panda_chain_demos import generate_chain_demos
    from sim_bridge.panda.chains import sample_chain

    stats = generate_chain_demos(tmp_path, chains=1, seed=3, static_size=50, gripper_size=42)
    _, tasks = sample_chain(3)
    ds = PandaEpisodeDataset(tmp_path, successful_only=False)
    eps = sorted((ds[i] for i in range(len(ds))), key=lambda e: e.seed)
    assert [e.family for e in eps] == tasks[:len(eps)] and [e.seed for e in eps] == list(range(30, 30 + len(eps)))
    assert stats["episodes"] == len(eps) >= 2 and eps[0].rgb_static.shape[1:] == (50, 50, 3)
    # the second subtask starts where the first ended, not at the home pose
    assert np.abs(eps[1].proprio[0, :3] - eps[0].proprio[-1, :3]).max() < 0.03
    assert np.abs(eps[1].proprio[0, :3] - eps[0].proprio[0, :3]).max() > 0.03
    assert generate_chain_demos(tmp_path, chains=1, seed=3)["skipped_chains"] == 1


def test_takeover_chains_record_the_experts_recovery_from_the_policys_states(tmp_path):
    from lcb_ros.policy.runner import ActResult
    from lcb_ros.training.panda_chain_demos import PolicyFirst, generate_chain_demos
    from sim_bridge.panda.chains import sample_chain

    class Encoder:
        def encode_one(self, text):
            return np.zeros(4, np.float32)

    class Drifter:  # a "policy" that only ever raises the hand: never solves, always leaves a new state
        def reset(self):
            pass

        def act(self, obs, latent, age):
            return ActResult(np.array([0, 0, 0.5, 0, 0, 0, 1], np.float32), False, "ok")

    with pytest.raises(ValueError, match="500"):
        PolicyFirst(Drifter(), Encoder(), 500)
    stats = generate_chain_demos(tmp_path, chains=1, seed=3, static_size=50, gripper_size=42,
                                 policy_first=PolicyFirst(Drifter(), Encoder(), 30))
    _, tasks = sample_chain(3)
    ds = PandaEpisodeDataset(tmp_path, successful_only=False)
    eps = sorted((ds[i] for i in range(len(ds))), key=lambda e: e.seed)
    assert stats["episodes"] == len(eps) >= 2 and [e.family for e in eps] == tasks[:len(eps)]
    assert all(len(e) == len(e.actions) == len(e.low_level_instructions) for e in eps)
    clean = generate_chain_demos(tmp_path / "clean", chains=1, seed=3, static_size=50, gripper_size=42)
    first_clean = PandaEpisodeDataset(tmp_path / "clean", successful_only=False)[0]
    assert clean["episodes"] >= 1
    # the takeover starts above where the expert's own episode starts: the policy moved the hand first
    assert eps[0].proprio[0, 2] > first_clean.proprio[0, 2] + 0.01
