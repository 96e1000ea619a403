"""The 7-DoF Panda policy and its runner, on tiny configs: action scaling and clipping, the binary
gripper head, hold rules, checkpoints bit-exact, bad input named."""
import numpy as np
import pytest
import torch

from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig, is_panda_checkpoint
from lcb_ros.policy.configuration_policy import PolicyConfig
from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel
from lcb_ros.policy.panda_runner import PandaPolicyRunner, load_runner
from lcb_ros.policy.runner import PolicyRunnerConfig


def make_model(seed=0, **overrides):
    torch.manual_seed(seed)
    return PandaPolicyModel(PandaPolicyConfig.tiny(**overrides))


def batch(cfg, b=4, seed=0, factor=1):
    g = torch.Generator().manual_seed(seed)
    s, w = cfg.static_size * factor, cfg.gripper_size * factor
    action = torch.rand(b, 7, generator=g) * 2 - 1
    action[:, 6] = torch.where(action[:, 6] >= 0, 1.0, -1.0)
    return {"rgb_static": torch.randint(0, 256, (b, s, s, 3), generator=g, dtype=torch.uint8),
            "rgb_gripper": torch.randint(0, 256, (b, w, w, 3), generator=g, dtype=torch.uint8),
            "proprio": torch.randn(b, 15, generator=g), "latent": torch.randn(b, cfg.latent_dim, generator=g),
            "action": action}


def obs(cfg, gripper_cmd=1.0, size=None):
    rng = np.random.default_rng(0)
    proprio = rng.normal(size=15).astype(np.float32)
    proprio[14] = gripper_cmd
    s = size or cfg.static_size
    return {"rgb_static": rng.integers(0, 256, (s, s, 3), dtype=np.uint8),
            "rgb_gripper": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8), "proprio": proprio}


def set_head_bias(model, bias):
    last = model.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(bias, dtype=torch.float32))


def test_forward_gives_finite_loss_with_gradient_into_the_latent():
    model = make_model()
    b = batch(model.config)
    b["latent"].requires_grad_(True)
    loss, logs = model(b)
    loss.backward()
    assert torch.isfinite(loss) and set(logs) >= {"mse", "bce", "gripper_acc"}
    assert b["latent"].grad is not None and b["latent"].grad.abs().sum() > 0


def test_predict_unnormalises_then_clips_deltas_to_unit_range():
    model = make_model()
    model.set_normalization({"action_mean": torch.full((6,), 0.1), "action_std": torch.full((6,), 0.5),
                             "proprio_mean": torch.zeros(15), "proprio_std": torch.ones(15)})
    set_head_bias(model, [0.4, -0.4, 1.0, 5.0, -5.0, 0.0, 2.0])
    out = model.select_action(batch(model.config, b=2))
    expected = [0.1 + 0.5 * 0.4, 0.1 - 0.5 * 0.4, 0.1 + 0.5, 1.0, -1.0, 0.1, 1.0]  # 2.6 and -2.4 clip
    np.testing.assert_allclose(out.numpy(), np.tile(expected, (2, 1)), atol=1e-6)


def test_gripper_is_a_binary_decision_on_the_logit_sign():
    model = make_model()
    set_head_bias(model, [0, 0, 0, 0, 0, 0, -0.01])
    assert torch.all(model.select_action(batch(model.config))[:, 6] == -1.0)
    set_head_bias(model, [0, 0, 0, 0, 0, 0, 0.01])
    assert torch.all(model.select_action(batch(model.config))[:, 6] == 1.0)


def test_a_few_steps_fit_a_fixed_batch_including_the_gripper():
    model = make_model()
    b = batch(model.config, b=8)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first = None
    for _ in range(60):
        loss, logs = model(b)
        first = first if first is not None else logs
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert logs["mse"] < 0.5 * first["mse"] and logs["bce"] < 0.5 * first["bce"]


def test_integer_multiple_images_are_box_averaged_and_other_sizes_named():
    model = make_model()
    cfg = model.config
    big = batch(cfg, factor=2)
    small = dict(big, rgb_static=torch.nn.functional.avg_pool2d(
        big["rgb_static"].permute(0, 3, 1, 2).float(), 2).round().permute(0, 2, 3, 1).to(torch.uint8))
    assert model.select_action(big).shape == (4, 7)
    assert model.select_action(small).shape == (4, 7)
    bad = dict(big, rgb_gripper=torch.zeros(4, 17, 17, 3, dtype=torch.uint8))
    with pytest.raises(ValueError, match=r"\(4, 17, 17, 3\)"):
        model.select_action(bad)
    with pytest.raises(ValueError, match=r"\(4, 14\)"):
        model.select_action(dict(big, proprio=torch.zeros(4, 14)))


@pytest.mark.parametrize("encoder", [{}, {"keypoint_scale": 10.0, "coord_channels": True}])
def test_save_and_load_are_bit_exact(tmp_path, encoder):
    model = make_model(seed=3, **encoder)
    model.set_normalization({"action_mean": torch.rand(6), "action_std": torch.rand(6) + 0.1,
                             "proprio_mean": torch.rand(15), "proprio_std": torch.rand(15) + 0.1,
                             "latent_mean": torch.rand(16), "latent_std": torch.rand(16) + 0.1})
    model.save_pretrained(tmp_path)
    loaded = PandaPolicyModel.from_pretrained(tmp_path)
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    b = batch(model.config)
    model.eval()
    assert torch.equal(model._outputs(b)[0], loaded._outputs(b)[0])
    assert is_panda_checkpoint(tmp_path) and load_runner(tmp_path).action_dim == 7
    # the learned softmax sharpness is a trained weight of each camera's encoder, or absent (old design)
    assert any("spatial_softmax" in k for k in model.state_dict()) == bool(encoder)


def test_runner_holds_with_zero_motion_and_keeps_the_gripper_command():
    model = make_model()
    set_head_bias(model, [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 3.0])  # would open and move if it acted
    runner = PandaPolicyRunner(model, PolicyRunnerConfig(latent_timeout=1.0, num_threads=0))
    z = np.ones(16, np.float32)
    closed = obs(model.config, gripper_cmd=-1.0)
    for latent, age, reason in ((None, None, "no_latent"), (z, 1.5, "stale_latent"),
                                (np.full(16, np.nan, np.float32), 0.0, "non_finite_latent")):
        r = runner.act(closed, latent, age)
        assert r.held and r.reason == reason
        np.testing.assert_array_equal(r.action, [0, 0, 0, 0, 0, 0, -1.0])
    assert runner.act(obs(model.config, gripper_cmd=1.0), None).action[6] == 1.0
    r = runner.act(closed, z, 0.9)
    assert not r.held and r.reason == "ok" and r.action[6] == 1.0 and np.all(r.action[:6] != 0)
    assert r.action.dtype == np.float32 and r.action.shape == (7,)


def test_runner_names_bad_observations_and_latents():
    model = make_model()
    runner = PandaPolicyRunner(model, PolicyRunnerConfig(num_threads=0))
    good = obs(model.config)
    with pytest.raises(ValueError, match="proprio"):
        runner.act(dict(good, proprio=np.zeros(14, np.float32)), np.zeros(16))
    with pytest.raises(ValueError, match=r"\(10, 12, 3\)"):
        runner.act(dict(good, rgb_static=np.zeros((10, 12, 3), np.uint8)), np.zeros(16))
    with pytest.raises(ValueError, match="missing 'rgb_gripper'"):
        runner.act({k: v for k, v in good.items() if k != "rgb_gripper"}, np.zeros(16))
    with pytest.raises(ValueError, match=r"\(5,\)"):
        runner.act(good, np.zeros(5))
    with pytest.raises(ValueError, match="-1.0"):
        runner.act(good, np.zeros(16), -1.0)


def test_config_validation_names_the_value_and_refuses_a_pushing_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="-3"):
        PandaPolicyConfig.tiny(static_size=-3)
    with pytest.raises(ValueError, match="1.5"):
        PandaPolicyConfig.tiny(latent_dropout=1.5)
    with pytest.raises(ValueError, match="8x8"):
        PandaPolicyConfig.tiny(gripper_size=8)
    PolicyConfig.tiny().save(tmp_path)
    with pytest.raises(ValueError, match="not a panda policy"):
        PandaPolicyConfig.load(tmp_path)
    with pytest.raises(ValueError, match="not a panda policy checkpoint"):
        load_runner(tmp_path)
