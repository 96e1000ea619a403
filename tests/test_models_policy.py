"""Policy model + runner on a tiny config: shapes, hold rules, normalisation, save/load, learning."""
import numpy as np
import pytest
import torch

from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig


def make_batch(cfg, b=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {
        "rgb": torch.randint(0, 256, (b, cfg.image_height, cfg.image_width, 3), generator=g, dtype=torch.uint8),
        "effector_xy": torch.rand(b, 2, generator=g),
        "effector_target_xy": torch.rand(b, 2, generator=g),
        "effector_history": torch.rand(b, cfg.history_length, 2, generator=g),
        "latent": torch.randn(b, cfg.latent_dim, generator=g),
        "action": 0.05 * torch.randn(b, cfg.action_dim, generator=g),
    }


def make_obs(cfg, h=None, w=None):
    return {"rgb": np.full((h or cfg.image_height, w or cfg.image_width, 3), 128, np.uint8),
            "effector_xy": np.array([0.3, 0.0], np.float32),
            "effector_target_xy": np.array([0.3, 0.0], np.float32)}


@pytest.fixture
def cfg():
    return PolicyConfig.tiny()


def test_forward_loss_and_predict_shapes(cfg):
    torch.manual_seed(0)
    model = PolicyModel(cfg)
    batch = make_batch(cfg)
    loss, logs = model(batch)
    assert loss.ndim == 0 and torch.isfinite(loss)
    assert set(logs) >= {"mse", "l1_m"}
    assert model.predict(batch).shape == (6, cfg.action_dim)


def test_integer_multiple_frames_are_box_averaged(cfg):
    """A 2x dataset frame gives the same action as the same frame box-resized (what the runner does)."""
    from lcb_ros.image_ops import resize_rgb

    torch.manual_seed(0)
    model = PolicyModel(cfg).eval()
    batch = make_batch(cfg, b=2)
    big = torch.randint(0, 256, (2, 2 * cfg.image_height, 2 * cfg.image_width, 3), dtype=torch.uint8)
    small = torch.from_numpy(np.stack([resize_rgb(x.numpy(), cfg.image_width, cfg.image_height) for x in big]))
    a = model._heads(dict(batch, rgb=big))[0]  # normalised output: no clipping
    b = model._heads(dict(batch, rgb=small))[0]
    other = model._heads(dict(batch, rgb=small.flip(1)))[0]
    assert torch.allclose(a, b, atol=1e-3) and not torch.allclose(a, other, atol=1e-3)
    with pytest.raises(ValueError, match=r"\(2, 48, 60, 3\)"):
        model(dict(batch, rgb=torch.zeros(2, 48, 60, 3, dtype=torch.uint8)))


def test_action_dim_is_a_config_field():
    cfg7 = PolicyConfig.tiny(action_dim=7)
    model = PolicyModel(cfg7)
    batch = make_batch(cfg7)
    assert model.select_action(batch).shape == (6, 7)


def test_predict_undoes_normalisation_and_clips(cfg):
    model = PolicyModel(cfg).eval()
    batch = make_batch(cfg)
    # Zero the last layer: the normalised output is 0, so the action equals the dataset mean.
    last = model.head[-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)
    stats = {"action_mean": torch.tensor([0.03, -0.02]), "action_std": torch.tensor([0.01, 0.01]),
             "state_mean": torch.zeros(4), "state_std": torch.ones(4), "history_std": torch.ones(2)}
    model.set_normalization(stats)
    assert torch.allclose(model.predict(batch), torch.tensor([[0.03, -0.02]]).expand(6, 2))
    stats["action_mean"] = torch.tensor([0.5, -0.5])  # outside the valid range -> clipped
    model.set_normalization(stats)
    assert torch.allclose(model.predict(batch), torch.tensor([[0.1, -0.1]]).expand(6, 2))


def test_latent_changes_the_action_and_gradients_reach_it(cfg):
    torch.manual_seed(0)
    model = PolicyModel(cfg).eval()
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.3)
    model.set_normalization({"action_mean": torch.zeros(2), "action_std": torch.full((2,), 1e-3),
                             "state_mean": torch.zeros(4), "state_std": torch.ones(4),
                             "history_std": torch.ones(2)})  # small std: no clipping
    batch = make_batch(cfg)
    batch["latent"].requires_grad_(True)
    loss, _ = model(batch)
    loss.backward()  # the LCB trainer back-propagates through the frozen policy into z_ACT
    assert batch["latent"].grad is not None and batch["latent"].grad.abs().sum() > 0
    other = dict(batch, latent=torch.randn_like(batch["latent"]))
    assert not torch.allclose(model.predict(batch), model.predict(other))


def test_loss_decreases_on_a_fixed_toy_batch(cfg):
    torch.manual_seed(0)
    model = PolicyModel(cfg)
    batch = make_batch(cfg, b=16)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = model(batch)[0].item()
    for _ in range(60):
        loss, _ = model(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert model(batch)[0].item() < 0.5 * first


def test_save_load_is_bit_exact(cfg, tmp_path):
    torch.manual_seed(1)
    model = PolicyModel(cfg)
    model.set_normalization({"action_mean": torch.tensor([0.01, 0.02]), "action_std": torch.tensor([0.03, 0.04]),
                             "state_mean": torch.rand(4), "state_std": torch.rand(4) + 0.1,
                             "history_std": torch.tensor([0.01, 0.02]),
                             "latent_mean": torch.rand(cfg.latent_dim), "latent_std": torch.rand(cfg.latent_dim) + 0.5})
    model.save_pretrained(tmp_path)
    loaded = PolicyModel.from_pretrained(tmp_path)
    assert loaded.config == model.config
    for (k, a), (_, b) in zip(model.state_dict().items(), loaded.state_dict().items()):
        assert torch.equal(a, b), k
    batch = make_batch(cfg)
    assert torch.equal(model.select_action(batch), loaded.select_action(batch))
    assert not list(tmp_path.glob("*.pt")) and not list(tmp_path.glob("*.bin"))


def test_bad_inputs_name_the_value(cfg):
    model = PolicyModel(cfg)
    batch = make_batch(cfg)
    with pytest.raises(ValueError, match=r"\(6, 10, 10, 3\)"):
        model(dict(batch, rgb=torch.zeros(6, 10, 10, 3, dtype=torch.uint8)))
    with pytest.raises(ValueError, match="latent"):
        model(dict(batch, latent=torch.zeros(6, 5)))
    with pytest.raises(ValueError, match="-3"):
        PolicyConfig(action_dim=-3)
    with pytest.raises(ValueError, match="1.5"):
        PolicyConfig(latent_dropout=1.5)
    with pytest.raises(ValueError, match="below 2x2"):
        PolicyConfig(image_width=16, image_height=16, conv_channels=(4, 4, 4, 4), conv_strides=(2, 2, 2, 2))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        PolicyConfig(conv_channels=(4, 4), conv_strides=(2, 3))
    with pytest.raises(ValueError, match="aux_dim.*3"):
        PolicyConfig(aux_dim=3)
    with pytest.raises(ValueError, match="bogus"):
        PolicyConfig.from_dict({"bogus": 1})
    with pytest.raises(ValueError, match="-1"):
        PolicyRunnerConfig(latent_timeout=-1)


def test_runner_acts_holds_and_validates(cfg):
    torch.manual_seed(0)
    runner = PolicyRunner(PolicyModel(cfg), PolicyRunnerConfig(latent_timeout=2.0, num_threads=0))
    assert (runner.latent_dim, runner.action_dim) == (cfg.latent_dim, 2)
    z = np.ones(cfg.latent_dim, np.float32) / np.sqrt(cfg.latent_dim)
    # Any camera size is resized to the network's input.
    ok = runner.act(make_obs(cfg, h=48, w=64), z, latent_age=0.5)
    assert not ok.held and ok.reason == "ok" and ok.action.shape == (2,) and ok.action.dtype == np.float32
    assert np.all(np.abs(ok.action) <= cfg.action_clip)
    for latent, age, reason in [(None, None, "no_latent"), (z, 2.5, "stale_latent"),
                                (np.full(cfg.latent_dim, np.nan, np.float32), 0.0, "non_finite_latent")]:
        r = runner.act(make_obs(cfg), latent, age)
        assert r.held and r.reason == reason and np.array_equal(r.action, np.zeros(2, np.float32))
    with pytest.raises(ValueError, match=r"\(3,\)"):
        runner.act(make_obs(cfg), np.zeros(3, np.float32), 0.0)
    with pytest.raises(ValueError, match="uint8"):
        runner.act(dict(make_obs(cfg), rgb=np.zeros((20, 20, 3), np.float32)), z, 0.0)
    with pytest.raises(ValueError, match="effector_xy"):
        runner.act({"rgb": make_obs(cfg)["rgb"]}, z, 0.0)
    with pytest.raises(ValueError, match="-1"):
        runner.act(make_obs(cfg), z, -1.0)


def test_runner_history_matches_dataset_convention(cfg):
    """The runner's history (t-1..t-k, first position repeated) equals what the model sees in training."""
    torch.manual_seed(0)
    model = PolicyModel(cfg)
    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0))
    positions = [np.array([0.3 + 0.01 * i, 0.0], np.float32) for i in range(4)]
    seen = []
    for p in positions:
        seen.append(runner._prepare(dict(make_obs(cfg), effector_xy=p))["effector_history"][0].numpy())
    assert np.allclose(seen[0], [positions[0], positions[0]])
    assert np.allclose(seen[1], [positions[0], positions[0]])
    assert np.allclose(seen[3], [positions[2], positions[1]])
    runner.reset()
    again = runner._prepare(dict(make_obs(cfg), effector_xy=positions[3]))["effector_history"][0].numpy()
    assert np.allclose(again, [positions[3], positions[3]])


@pytest.mark.parametrize("trace", [False, True], ids=["eager", "traced"])
def test_each_action_reads_the_latent_of_its_own_step(trace):
    """The runner keeps what the network computes from z alone between steps; an action must still
    be the network's answer to the latent given at that step, whatever was cached before."""
    cfg = PolicyConfig.tiny(goal_memory=False, action_clip=100.0)  # unclipped: actions tell latents apart
    torch.manual_seed(0)
    model = PolicyModel(cfg).eval()
    torch.nn.init.normal_(model.encoder.film.weight, std=0.1)  # FiLM starts as identity: let z reach the convs
    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0, trace=trace))
    frame = make_obs(cfg)  # the same effector every step: the history is that position repeated
    batch = {"rgb": torch.from_numpy(frame["rgb"])[None],
             "effector_xy": torch.from_numpy(frame["effector_xy"])[None],
             "effector_target_xy": torch.from_numpy(frame["effector_target_xy"])[None],
             "effector_history": torch.from_numpy(np.stack([frame["effector_xy"]] * cfg.history_length))[None]}
    z_a, z_b = np.random.default_rng(0).standard_normal((2, cfg.latent_dim)).astype(np.float32)
    z_c = z_a.copy()
    z_c[3] += 0.5  # one value apart
    expected = {}
    for name, z in (("a", z_a), ("b", z_b), ("c", z_c)):
        expected[name] = model.select_action(dict(batch, latent=torch.from_numpy(z)[None]))[0].numpy()
    assert not np.allclose(expected["a"], expected["b"]) and not np.allclose(expected["a"], expected["c"])
    reused = z_a.copy()  # a caller that refills one buffer in place
    for name, fill in (("a", z_a), ("a", z_a), ("b", z_b), ("c", z_c), ("a", z_a)):
        reused[:] = fill
        np.testing.assert_allclose(runner.act(frame, reused, 0.0).action, expected[name], atol=1e-6)
    # The code computed from z and given to predict is the same function as predict from z.
    many = dict(make_batch(cfg, b=3), latent=torch.from_numpy(np.stack([z_a, z_b, z_c])))
    with torch.no_grad():
        code = model.latent_code(many["latent"])
        without_latent = {k: v for k, v in many.items() if k != "latent"}
        torch.testing.assert_close(model.predict(without_latent, code), model.predict(many))


def test_latent_noise_is_applied_in_training_only():
    # The policy follows latents near the text embedding because it was trained on noisy ones.
    cfg = PolicyConfig.tiny(latent_noise_std=0.3, shift_augment_px=0)  # no other training randomness
    torch.manual_seed(0)
    model = PolicyModel(cfg)
    batch = make_batch(cfg)
    model.train()
    first, second = model._heads(batch)[0], model._heads(batch)[0]
    assert not torch.allclose(first, second)
    model.eval()
    torch.testing.assert_close(model._heads(batch)[0], model._heads(batch)[0], rtol=0, atol=0)


def test_after_reset_the_runner_reads_a_changed_model(cfg):
    torch.manual_seed(0)
    model = PolicyModel(PolicyConfig.tiny(goal_memory=False, action_clip=100.0)).eval()
    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0))
    z = np.random.default_rng(1).standard_normal(model.config.latent_dim).astype(np.float32)
    before = runner.act(make_obs(model.config), z, 0.0).action
    with torch.no_grad():
        model.latent_proj[0].weight.mul_(-1.0)  # e.g. a training step between evaluation episodes
    runner.reset()
    after = runner.act(make_obs(model.config), z, 0.0).action
    assert not np.allclose(before, after)
    np.testing.assert_array_equal(after, PolicyRunner(model, PolicyRunnerConfig(num_threads=0))
                                  .act(make_obs(model.config), z, 0.0).action)


def test_runner_from_pretrained(cfg, tmp_path):
    PolicyModel(cfg).save_pretrained(tmp_path)
    runner = PolicyRunner.from_pretrained(tmp_path, latent_timeout=1.0, num_threads=0)
    assert runner.config.latent_timeout == 1.0
    assert runner.act(make_obs(cfg), np.zeros(cfg.latent_dim, np.float32), None).reason == "ok"


@pytest.mark.parametrize("batch", [1, 3])
@pytest.mark.parametrize("strides", [(2, 2), (2, 1)])
def test_encoder_computes_the_textbook_film_encoder(batch, strides):
    # The encoder computes CoordConv + GroupNorm + FiLM + spatial softmax in cheaper forms
    # (coordinate term once per batch, FiLM inside the norm at batch 1, 1x1 conv as a matrix
    # product, expected coordinates as one product). A checkpoint must mean the same function.
    import torch.nn.functional as F

    cfg = PolicyConfig.tiny(conv_strides=strides, image_width=30, image_height=18)
    torch.manual_seed(0)
    enc = PolicyModel(cfg).encoder.eval()
    with torch.no_grad():
        for p in enc.parameters():
            p.copy_(torch.randn_like(p) * 0.5)
    image, z = torch.rand(batch, 3, 18, 30) - 0.5, torch.randn(batch, cfg.latent_dim)

    ys, xs = torch.linspace(-1, 1, 18), torch.linspace(-1, 1, 30)
    x = torch.cat([image, torch.stack(torch.meshgrid(xs, ys, indexing="xy")).expand(batch, 2, 18, 30)], 1)
    film = enc.film(z).split([c for c in cfg.conv_channels for _ in (0, 1)], dim=-1)
    for i, (conv, norm) in enumerate(zip(enc.convs, enc.norms)):
        gamma, beta = film[2 * i][:, :, None, None], film[2 * i + 1][:, :, None, None]
        x = F.relu(norm(conv(x)) * (1 + gamma) + beta)
    maps = enc.keypoint_conv(x)
    if enc.spatial_softmax.log_scale is not None:
        maps = maps * enc.spatial_softmax.log_scale.exp()
    attn = maps.flatten(2).softmax(-1).view(maps.shape)
    h, w = maps.shape[-2:]
    ex = (attn.sum(2) * torch.linspace(-1, 1, w)).sum(-1)
    ey = (attn.sum(3) * torch.linspace(-1, 1, h)).sum(-1)
    expected = torch.cat([ex, ey, x.mean(dim=(2, 3))], 1)

    with torch.no_grad():
        got = enc(image, z)
    assert enc.spatial_softmax.coords.shape == (h * w, 2)  # kept for the map size the config gives
    torch.testing.assert_close(got, expected.detach(), atol=1e-5, rtol=1e-5)
