"""Step dataset, in-process collection, and `lcb train policy` end to end on a tiny config."""
import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from lcb_ros.training.collect import CollectConfig, MemoryEpisode, collect
from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig


def fake_episode(T, success=True, family="separate", offset=0.0, labelled=False):
    xy = np.stack([np.linspace(0.3, 0.4, T), np.full(T, offset)], 1).astype(np.float32)
    return MemoryEpisode(rgb=np.zeros((T, 24, 32, 3), np.uint8), actions=np.full((T, 2), 0.01, np.float32),
                         effector_xy=xy, effector_target_xy=xy + 0.001, instruction=f"push {offset}",
                         low_level_instructions=[f"push {offset}"] * T, stages=["regular"] * T,
                         family=family, seed=0, success=success, expert_labelled=labelled)


class ConstantEncoder:
    dim = 8

    def encode(self, texts):
        return np.stack([np.full(8, len(t), np.float32) / np.sqrt(8 * len(t) ** 2) for t in texts])


def test_step_dataset_history_filtering_and_stats():
    eps = [fake_episode(5), fake_episode(3, success=False), fake_episode(4, offset=0.1),
           fake_episode(2, success=False, labelled=True)]
    ds = StepDataset(eps, StepDatasetConfig(history_length=2, preload=True), encoder=ConstantEncoder())
    assert ds.episode_ids == [0, 2, 3]  # the failed, unlabelled demonstration is dropped
    assert len(ds) == 5 + 4 + 2
    item = ds[6]  # episode 2 (local 1), t = 1
    assert item["t"] == 1 and item["instruction"] == "push 0.1"
    xy = eps[2].effector_xy
    assert torch.allclose(item["effector_history"], torch.from_numpy(np.stack([xy[0], xy[0]])))
    item = ds[3]  # episode 0, t = 3: history t-1, t-2
    assert torch.allclose(item["effector_history"], torch.from_numpy(eps[0].effector_xy[[2, 1]]))
    assert item["latent"].shape == (8,) and item["rgb"].dtype == torch.uint8
    stats = ds.compute_stats()
    assert stats["action_mean"].shape == (2,) and stats["latent_std"].shape == (8,)
    assert torch.all(stats["latent_std"] > 0)
    loader = torch.utils.data.DataLoader(ds, batch_size=4)
    batch = next(iter(loader))
    assert batch["rgb"].shape == (4, 24, 32, 3) and len(batch["instruction"]) == 4
    with pytest.raises(ValueError, match="11"):
        ds.get_batch([0, 11])
    with pytest.raises(ValueError, match="only_successful"):
        StepDataset([fake_episode(3, success=False)])


@pytest.fixture(scope="module")
def separate_episodes():
    return collect(CollectConfig(families=("separate",), episodes_per_family=2, seed=3, noise_std=0.02,
                                 noise_fraction=1.0, image_width=32, image_height=24), progress=False)


def test_collect_stores_resized_frames_and_clean_expert_labels(separate_episodes):
    ep = separate_episodes[0]
    T = len(ep.actions)
    assert ep.rgb.shape == (T, 24, 32, 3) and ep.rgb.dtype == np.uint8 and ep.rgb.max() > 0
    assert len(ep.low_level_instructions) == T and ep.family == "separate"
    # Noise was executed, not stored: the effector moves differently from the labels.
    assert np.all(np.abs(ep.actions) <= 0.1 + 1e-6)
    moved = np.diff(ep.effector_target_xy, axis=0)
    assert not np.allclose(moved, ep.actions[:-1], atol=1e-4)


def test_train_policy_end_to_end_writes_a_loadable_checkpoint(tmp_path):
    from lcb_ros.policy import PolicyRunner
    from lcb_ros.training.train_policy import TrainPolicyConfig, train_policy

    out = tmp_path / "policy"
    cfg = TrainPolicyConfig(out=str(out), collect_episodes=2, eval_families=("separate",), steps=6, eval_max_steps=5,
                            batch_size=4, warmup_steps=2, log_every=2, save_every=3, eval_episodes=1,
                            policy={"conv_channels": [4, 8], "conv_strides": [2, 1], "hidden_dim": 16,
                                    "num_keypoints": 8, "image_width": 32, "image_height": 24})
    summary = train_policy(cfg)
    assert summary["steps"] == 6 and summary["evals"][0]["per_family"].keys() == {"separate"}
    runner = PolicyRunner.from_pretrained(out, num_threads=0)
    assert runner.policy_config.image_width == 32 and runner.latent_dim == 384
    assert torch.any(runner.model.latent_mean != 0)  # normalisation stats were saved
    assert torch.any(runner.model.aux_mean != 0)  # the goal head's stats came from the experts' goals
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2, 4, 6]
    assert all("block_err_cm" in r and "goal_err_cm" in r for r in log)  # the goal head was supervised
    # resume: continues from the saved step, not from scratch
    cfg.steps, cfg.resume, cfg.eval_episodes = 8, True, 0
    assert train_policy(cfg)["steps"] == 8
    def steps_logged():
        return [json.loads(line)["step"] for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert steps_logged() == [2, 4, 6, 8]
    # a fresh run into the same directory (a recipe's rerun of a stopped stage) logs only itself
    cfg.steps, cfg.resume = 4, False
    train_policy(cfg)
    assert steps_logged() == [2, 4]
    with pytest.raises(ValueError, match="/does/not/exist"):
        TrainPolicyConfig(data=("/does/not/exist",), out=str(out))


@pytest.mark.parametrize("argv, parsed", [
    (["train", "policy", "--out", "x", "--collect-episodes", "1"], ("steps", 20000)),
    (["train", "controller", "--policy", "p", "--data", "d", "--out", "o"], ("batch_size", 512)),
])
def test_cli_registration_is_import_light(argv, parsed):
    code = ("import sys; import lcb_ros.cli as c; p = c.build_parser(); "
            f"a = p.parse_args({argv!r}); print(getattr(a, {parsed[0]!r}), 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == f"{parsed[1]} False"


def test_lr_schedule_anneals_over_the_step_or_time_budget(tmp_path):
    from lcb_ros.training.train_policy import TrainPolicyConfig, budget_fraction, lr_at

    cfg = TrainPolicyConfig(out=str(tmp_path), collect_episodes=1, steps=1000, warmup_steps=100, lr=1e-3)
    assert lr_at(0, cfg) == pytest.approx(1e-5)
    assert lr_at(100, cfg) == pytest.approx(1e-3)
    assert lr_at(999, cfg) == pytest.approx(5e-5, rel=0.01)
    cfg.max_minutes = 1.0
    # half the steps but the full minute used: the schedule is at its end
    assert budget_fraction(500, 60.0, cfg) == 1.0
    assert lr_at(500, cfg, budget_fraction(500, 60.0, cfg)) == pytest.approx(5e-5)


def test_a_policy_trains_on_frames_twice_its_input_size(tmp_path):
    from lcb_ros.policy import PolicyModel
    from lcb_ros.training.train_policy import TrainPolicyConfig, train_policy
    from sim_bridge.dataset import generate

    generate(tmp_path / "data", ["separate"], 2, 7, workers=1, image_size=(64, 36), progress=False, routes="named")
    tiny = {"conv_channels": [4, 8], "conv_strides": [2, 1], "hidden_dim": 16, "num_keypoints": 8}
    cfg = TrainPolicyConfig(data=(str(tmp_path / "data"),), out=str(tmp_path / "policy"), steps=2, batch_size=4,
                            warmup_steps=1, log_every=1, save_every=2,
                            policy={**tiny, "image_width": 32, "image_height": 18})
    train_policy(cfg)
    config = PolicyModel.from_pretrained(tmp_path / "policy").config
    assert (config.image_width, config.image_height) == (32, 18)  # the input size, not the frames'
    cfg.policy = {**tiny, "image_width": 30, "image_height": 18}
    with pytest.raises(ValueError, match="30x18"):
        train_policy(cfg)
