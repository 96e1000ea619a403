"""The goal-conditioned action head (action_head_input="goal"): what it sees, the expert's goal
in training only, gradients to z at run time, save/load, and bad configs."""
import numpy as np
import pytest
import torch

from lcb_ros.cli_models import _overrides
from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig
from test_models_policy_goal import make_batch, obs


def controller_config(**overrides):
    base = dict(action_head_input="goal", goal_teacher_forcing=1.0, goal_memory=False,
                shift_augment_px=0)  # no random shift: two calls see the same image
    base.update(overrides)
    return PolicyConfig.tiny(**base)


def normalised_actions(model, batch):
    return model._heads(batch)[0]


def test_in_training_the_head_acts_on_the_expert_goal_and_not_on_the_image():
    torch.manual_seed(0)
    model = PolicyModel(controller_config()).train()
    batch = make_batch(model.config)
    other_image = dict(batch, rgb=255 - batch["rgb"])
    assert torch.allclose(normalised_actions(model, batch), normalised_actions(model, other_image))
    assert not torch.allclose(normalised_actions(model, batch),
                              normalised_actions(model, dict(batch, aux_target=batch["aux_target"] + 0.05)))
    # A row without a known goal falls back to the goal head's prediction, which sees the image.
    batch["aux_target"][0] = float("nan")
    other_image["aux_target"] = batch["aux_target"]
    a, b = normalised_actions(model, batch), normalised_actions(model, other_image)
    assert not torch.allclose(a[0], b[0]) and torch.allclose(a[1:], b[1:])


def test_the_expert_goal_trains_the_head_only_through_the_action_loss():
    torch.manual_seed(0)
    model = PolicyModel(controller_config(aux_weight=0.0, slot_weight=0.0)).train()
    loss, _ = model(make_batch(model.config))
    loss.backward()
    assert all(p.grad is None or not p.grad.any() for p in model.encoder.parameters())
    assert any(p.grad is not None and p.grad.any() for p in model.head.parameters())


def test_at_run_time_the_goal_head_drives_the_action_and_gradients_reach_z():
    torch.manual_seed(0)
    model = PolicyModel(controller_config()).eval()
    batch = make_batch(model.config)
    # Evaluation ignores the expert's goal even when the batch carries one.
    with_expert = normalised_actions(model, batch)
    assert torch.allclose(with_expert, normalised_actions(model, dict(batch, aux_target=batch["aux_target"] + 0.05)))
    assert not torch.allclose(with_expert, normalised_actions(model, dict(batch, rgb=255 - batch["rgb"])))
    # The LCB trainer's policy term: a frozen policy, d(action loss)/d(z) through the goal head.
    model.requires_grad_(False)
    latent = batch["latent"].clone().requires_grad_(True)
    loss, _ = model({k: v for k, v in dict(batch, latent=latent).items() if k != "aux_target"})
    loss.backward()
    assert latent.grad is not None and latent.grad.abs().sum() > 0


def test_goal_input_noise_perturbs_only_the_forced_goal():
    torch.manual_seed(0)
    model = PolicyModel(controller_config(goal_input_noise_m=0.02)).train()
    batch = make_batch(model.config)
    assert not torch.allclose(normalised_actions(model, batch), normalised_actions(model, batch))
    model.eval()
    assert torch.allclose(normalised_actions(model, batch), normalised_actions(model, batch))


def test_a_controller_policy_saves_loads_and_runs(tmp_path):
    torch.manual_seed(0)
    model = PolicyModel(controller_config())
    model.save_pretrained(tmp_path)
    loaded = PolicyModel.from_pretrained(tmp_path)
    assert loaded.config.action_head_input == "goal" and loaded.config.goal_teacher_forcing == 1.0
    batch = make_batch(model.config)
    assert torch.equal(model.eval().predict(batch), loaded.eval().predict(batch))
    runner = PolicyRunner.from_pretrained(tmp_path, num_threads=0)
    result = runner.act(obs(model.config, 100), np.zeros(model.config.latent_dim, np.float32), 0.0)
    assert result.action.shape == (2,) and not result.held and runner.goal_memory is None


@pytest.mark.parametrize("overrides, named", [
    (dict(action_head_input="goals"), "'goals'"),
    (dict(action_head_input="goal", goal_memory=True), "goal_memory=True"),
    (dict(action_head_input="goal", goal_memory=False, aux_dim=0, num_block_slots=0), "aux_dim=0"),
    (dict(goal_teacher_forcing=1.5), "1.5"),
    (dict(goal_input_noise_m=-0.01), "-0.01"),
])
def test_bad_controller_configs_name_the_value(overrides, named):
    with pytest.raises(ValueError, match=named.replace("(", r"\(")):
        PolicyConfig.tiny(**overrides)


def test_set_takes_a_bare_word_as_a_string():
    assert _overrides(["action_head_input=goal", "goal_teacher_forcing=1.0", "goal_memory=false",
                       "conv_channels=8,16"]) == {
        "action_head_input": "goal", "goal_teacher_forcing": 1.0, "goal_memory": False, "conv_channels": [8, 16]}
    with pytest.raises(ValueError, match="'1.0.0'"):
        _overrides(["goal_input_noise_m=1.0.0"])


def test_a_given_goal_replaces_the_goal_heads_prediction():
    torch.manual_seed(0)
    model = PolicyModel(controller_config()).eval()
    batch = make_batch(model.config)
    goal = batch.pop("aux_target")
    goal[0] = float("nan")  # this row keeps the prediction
    a = normalised_actions(model, dict(batch, goal_override=goal))
    b = normalised_actions(model, dict(batch, goal_override=goal, rgb=255 - batch["rgb"]))
    assert torch.allclose(a[1:], b[1:]) and not torch.allclose(a[0], b[0])
    # What the runner does with goal=: the same action as the batch path, and a different one without.
    runner = PolicyRunner(model)
    z = np.zeros(model.config.latent_dim, np.float32)
    given = runner.act(obs(model.config, 100), z, 0.0, goal=[0.3, 0.0, 0.4, 0.1]).action
    runner.reset()
    assert not np.allclose(given, runner.act(obs(model.config, 100), z, 0.0).action)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        runner.act(obs(model.config, 100), z, 0.0, goal=[0.3, 0.0, 0.4])
    plain = PolicyRunner(PolicyModel(PolicyConfig.tiny(aux_dim=0, num_block_slots=0, goal_memory=False)))
    with pytest.raises(ValueError, match="aux_dim=0"):
        plain.act(obs(plain.policy_config, 100), z, 0.0, goal=[0.3, 0.0, 0.4, 0.1])


@pytest.mark.parametrize("config", [controller_config(), PolicyConfig.tiny()], ids=["controller", "goal-memory"])
def test_a_traced_runner_acts_as_the_eager_one(config):
    torch.manual_seed(0)
    model = PolicyModel(config).eval()
    eager, traced = PolicyRunner(model), PolicyRunner(model, PolicyRunnerConfig(trace=True))
    rng = np.random.default_rng(0)
    z_a, z_b = rng.standard_normal((2, config.latent_dim)).astype(np.float32)
    for step, (value, z, goal) in enumerate([(90, z_a, None), (120, z_a, None), (150, z_b, None),
                                             (60, z_b, [0.3, 0.0, 0.4, 0.1])]):
        frame = obs(config, value)
        frame["effector_xy"] = frame["effector_xy"] + 0.01 * step
        a, b = eager.act(frame, z, 0.0, goal=goal), traced.act(frame, z, 0.0, goal=goal)
        np.testing.assert_allclose(a.action, b.action, atol=1e-5)
        if config.goal_memory:
            np.testing.assert_allclose(eager.goal_memory, traced.goal_memory, atol=1e-5)
    assert len(traced._traced) >= 2  # one trace per input layout (memory given or not; a given goal)


def test_a_runner_whose_trace_fails_warns_once_and_acts_eager(monkeypatch):
    import warnings

    import lcb_ros.policy.runner as runner_module

    def no_torchscript(*args, **kwargs):
        raise RuntimeError("TorchScript is not available")
    monkeypatch.setattr(runner_module, "trace_policy", no_torchscript)
    torch.manual_seed(0)
    model = PolicyModel(controller_config()).eval()
    eager, traced = PolicyRunner(model), PolicyRunner(model, PolicyRunnerConfig(trace=True))
    z = np.random.default_rng(0).standard_normal(model.config.latent_dim).astype(np.float32)
    with pytest.warns(RuntimeWarning, match="TorchScript is not available"):
        first = traced.act(obs(model.config, 90), z, 0.0)
    np.testing.assert_array_equal(first.action, eager.act(obs(model.config, 90), z, 0.0).action)
    assert not traced.config.trace and not first.held
    with warnings.catch_warnings(record=True) as later:
        warnings.simplefilter("always")
        traced.act(obs(model.config, 120), z, 0.0)
    assert not [w for w in later if issubclass(w.category, RuntimeWarning)]
