"""`lcb train controller`: the goal-conditioned head refit on state alone, the rest of the policy untouched."""
import json

import numpy as np
import pytest
import torch

from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner
from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig
from lcb_ros.training.train_controller import TrainControllerConfig, train_controller


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from sim_bridge.dataset import generate

    root = tmp_path_factory.mktemp("demos")
    generate(root, ["block_to_block"], 2, 11, workers=1, image_size=(32, 24), progress=False, routes="named")
    return root


def steps_of(root, history=2):
    from sim_bridge.dataset import EpisodeDataset

    ds = EpisodeDataset(root)
    return StepDataset([ds[i] for i in range(len(ds))], StepDatasetConfig(history_length=history))


def saved_policy(path, demos, **overrides):
    torch.manual_seed(0)
    model = PolicyModel(PolicyConfig.tiny(action_head_input="goal", goal_teacher_forcing=1.0, goal_memory=False,
                                          **overrides))
    model.set_normalization(steps_of(demos).compute_stats())
    model.save_pretrained(path)
    return model


def test_the_refit_changes_only_the_head_and_lowers_its_loss(tmp_path, demos):
    before = saved_policy(tmp_path / "policy", demos)
    steps = steps_of(demos)
    fixed = steps.get_state_batch(np.arange(len(steps)))
    loss_before = before.eval().controller_forward(fixed)[0].item()
    summary = train_controller(TrainControllerConfig(policy=str(tmp_path / "policy"), data=(str(demos),),
                                                     out=str(tmp_path / "refit"), steps=60, batch_size=32,
                                                     lr=3e-3, warmup_steps=5, log_every=20))
    after = PolicyModel.from_pretrained(tmp_path / "refit").eval()
    old, new = before.state_dict(), after.state_dict()
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed and all(k.startswith("head.") for k in changed)
    assert after.controller_forward(fixed)[0].item() < loss_before
    assert after.config.notes["controller"]["steps"] == 60 and summary["rows"] == len(steps)
    log = [json.loads(line) for line in (tmp_path / "refit" / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [20, 40, 60]
    runner = PolicyRunner.from_pretrained(tmp_path / "refit", num_threads=0)
    assert runner.model.config.action_head_input == "goal"


def test_goal_noise_changes_the_fit_and_is_saved_with_the_policy(tmp_path, demos):
    saved_policy(tmp_path / "policy", demos)
    heads = {}
    for noise in (None, 0.01):
        out = tmp_path / f"refit_{noise}"
        train_controller(TrainControllerConfig(policy=str(tmp_path / "policy"), data=(str(demos),), out=str(out),
                                               steps=10, batch_size=32, warmup_steps=2, goal_noise_m=noise))
        model = PolicyModel.from_pretrained(out)
        heads[noise] = model.head.state_dict()
        assert model.config.goal_input_noise_m == (noise or 0.0)
        assert model.config.notes["controller"]["goal_noise_m"] == (noise or 0.0)
    assert any(not torch.equal(heads[None][k], heads[0.01][k]) for k in heads[None])   # same seed, other fit


def test_the_state_batch_is_the_batch_without_frames(demos):
    steps = steps_of(demos)
    rows = np.array([0, 3, 5])
    full, state = steps.get_batch(rows), steps.get_state_batch(rows)
    assert "rgb" not in state and set(full) - set(state) == {"rgb"}
    assert all(torch.equal(full[k], state[k]) for k in state)


def test_only_a_goal_conditioned_policy_with_known_goals_is_refit(tmp_path, demos):
    torch.manual_seed(0)
    PolicyModel(PolicyConfig.tiny()).save_pretrained(tmp_path / "features")
    with pytest.raises(ValueError, match="'features'"):
        train_controller(TrainControllerConfig(policy=str(tmp_path / "features"), data=(str(demos),),
                                               out=str(tmp_path / "out"), steps=1))
    model = saved_policy(tmp_path / "policy", demos)
    batch = steps_of(demos).get_state_batch(np.arange(4))
    batch["aux_target"][1] = float("nan")
    with pytest.raises(ValueError, match="1 unknown rows"):
        model.controller_forward(batch)


@pytest.mark.parametrize("field, value, named", [
    ("policy", "/no/such/policy", "/no/such/policy"),
    ("data", ("/no/such/data",), "/no/such/data"),
    ("out", "SAME", "is the input policy"),
    ("batch_size", 0, "batch_size must be >= 1, got 0"),
    ("lr", -1.0, "-1.0"),
    ("goal_noise_m", -0.01, "goal_noise_m must be >= 0 .* got -0.01"),
])
def test_bad_controller_runs_name_the_value(tmp_path, demos, field, value, named):
    saved_policy(tmp_path / "policy", demos)
    args = dict(policy=str(tmp_path / "policy"), data=(str(demos),), out=str(tmp_path / "out"))
    args[field] = str(tmp_path / "policy") if value == "SAME" else value
    with pytest.raises(ValueError, match=named):
        TrainControllerConfig(**args)

