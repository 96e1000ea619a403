"""What the Panda policy can read besides the cameras and the 15 proprioception values: the commanded
TCP target (the env reports it, the dataset keeps it, training and the runner read it and name its
absence, the offset wraps angles) and the expert's waypoint (recorded per step, an auxiliary target
of the waypoint head)."""
import numpy as np
import pytest
import torch

from lcb_ros.policy.configuration_panda_policy import PandaPolicyConfig
from lcb_ros.policy.modeling_panda_policy import PandaPolicyModel, target_offset
from lcb_ros.policy.panda_runner import PandaPolicyRunner
from lcb_ros.policy.runner import PolicyRunnerConfig
from lcb_ros.training.train_panda_policy import PandaStepData
from sim_bridge.panda import constants as C
from sim_bridge.panda.dataset import PandaEpisodeDataset, generate
from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
from sim_bridge.panda.experts import Grip, Move, make_expert


class Encoder:
    def encode(self, texts):
        return np.eye(len(texts), 16, dtype=np.float32)


def test_observation_target_is_the_commanded_pose_the_next_action_moves():
    env = PandaEnv(PandaEnvConfig(render=False))
    try:
        obs = env.reset(seed=1, task="open_drawer")
        np.testing.assert_allclose(obs.target, np.r_[C.HOME_TCP, C.DOWN_EULER], atol=1e-6)
        action = np.array([1.0, -0.5, 0.0, 0.0, 0.0, 0.4, 1.0], np.float32)
        after = env.step(action)[0]
        expected = obs.target + np.r_[action[:3] * C.POSITION_SCALE, action[3:6] * C.EULER_SCALE]
        np.testing.assert_allclose(after.target, expected, atol=1e-6)
        # the arm lags the target: the measured pose has not arrived yet
        assert np.linalg.norm(after.target[:3] - after.proprio[:3]) > 1e-3
    finally:
        env.close()


def test_offset_wraps_roll_at_plus_minus_pi():
    target = torch.tensor([[0.5, 0.0, 0.2, np.pi, 0.0, 0.1]])
    proprio = torch.zeros(1, 15)
    proprio[0, :6] = torch.tensor([0.49, 0.01, 0.2, -np.pi + 0.002, 0.0, 0.0])
    offset = target_offset(target, proprio)[0]
    np.testing.assert_allclose(offset.numpy(), [0.01, -0.01, 0.0, -0.002, 0.0, 0.1], atol=1e-5)
    with pytest.raises(ValueError, match=r"target batch has shape \(1, 3\)"):
        target_offset(target[:, :3], proprio)


def test_recorded_episodes_keep_the_target_and_training_batches_carry_it(tmp_path):
    generate(tmp_path, ["turn_on_led"], episodes=1, seed=4, workers=1, static_size=50, gripper_size=42,
             progress=False)
    ep = PandaEpisodeDataset(tmp_path)[0]
    assert ep.target.shape == (len(ep), 6)
    np.testing.assert_allclose(ep.target[0], np.r_[C.HOME_TCP, C.DOWN_EULER], atol=1e-6)
    data = PandaStepData([ep], 50, 42, Encoder(), with_target=True)
    batch = data.get_batch([0, 3])
    np.testing.assert_array_equal(batch["target"].numpy(), ep.target[[0, 3]])
    stats = data.compute_stats()
    assert stats["target_offset_std"].shape == (6,) and float(stats["target_offset_std"].min()) == pytest.approx(0.005)
    model = PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=16, static_size=25, gripper_size=21,
                                                    target_input=True))
    model.set_normalization(stats)
    loss, _ = model(batch)
    assert torch.isfinite(loss)
    del batch["target"]
    with pytest.raises(ValueError, match="needs 'target'"):
        model(batch)


def test_training_with_target_input_names_episodes_recorded_without_it(tmp_path):
    from tests.test_panda_policy_training import write_dataset

    ds = PandaEpisodeDataset(write_dataset(tmp_path))  # hand-built records: no target.npy
    episodes = [ds[i] for i in range(len(ds))]
    assert episodes[0].target is None
    PandaStepData(episodes, 50, 42, Encoder())  # a policy without target_input does not need it
    with pytest.raises(ValueError, match=r"2 episodes have no target.npy .*'open_drawer/ep_000000'"):
        PandaStepData(episodes, 50, 42, Encoder(), with_target=True)


def test_runner_reads_the_target_and_names_a_missing_or_bad_one():
    torch.manual_seed(0)
    model = PandaPolicyModel(PandaPolicyConfig.tiny(target_input=True))
    with torch.no_grad():
        model.head[-1].bias.zero_()
    runner = PandaPolicyRunner(model, PolicyRunnerConfig(num_threads=0))
    rng = np.random.default_rng(0)
    proprio = rng.normal(size=15).astype(np.float32)
    obs = {"rgb_static": rng.integers(0, 256, (24, 24, 3), dtype=np.uint8),
           "rgb_gripper": rng.integers(0, 256, (16, 16, 3), dtype=np.uint8), "proprio": proprio,
           "target": np.r_[proprio[:3], proprio[3:6]].astype(np.float32)}
    z = rng.normal(size=16).astype(np.float32)
    still = runner.act(obs, z).action
    moved = runner.act({**obs, "target": obs["target"] + np.float32(0.05)}, z).action
    assert not np.allclose(still[:6], moved[:6])  # the lag changes the action
    with pytest.raises(ValueError, match="target is None"):
        runner.act({**obs, "target": None}, z)
    with pytest.raises(ValueError, match=r"obs target must be 6 finite numbers.*nan"):
        runner.act({**obs, "target": np.r_[np.nan, obs["target"][1:]]}, z)
    no_target = {k: v for k, v in obs.items() if k != "target"}
    with pytest.raises(ValueError, match="missing 'target'"):
        runner.act(no_target, z)
    assert runner.act(no_target, None).held  # holding needs no target


def test_expert_waypoint_is_the_move_it_drives_to_or_the_target_while_gripping():
    env = PandaEnv(PandaEnvConfig(render=False))
    try:
        env.reset(seed=3, task="lift_red_block")
        expert = make_expert("lift_red_block")
        expert.reset(env)
        seen, grips = set(), []
        block = env.state().blocks["red"].pos
        for _ in range(200):
            action = expert.act(env)
            if not expert.phases:
                break
            phase, waypoint = expert.phases[0], expert.waypoint(env)
            if isinstance(phase, Move):
                want = [*np.clip(phase.pos, C.TARGET_LOW, C.TARGET_HIGH), phase.yaw]
            else:
                assert isinstance(phase, Grip)
                want = [*env.target_pos, env.target_euler[2]]
                grips.append(waypoint)
            np.testing.assert_allclose(waypoint, want, atol=1e-6)
            seen.add(type(phase).__name__)
            env.step(action)
        assert seen == {"Move", "Grip"}
        np.testing.assert_allclose(grips[-1][:2], block[:2], atol=0.01)  # it closed on the red block
        np.testing.assert_allclose(expert.waypoint(env), [*env.target_pos, env.target_euler[2]], atol=1e-6)  # done
    finally:
        env.close()


def waypoint_model(**overrides):
    torch.manual_seed(0)
    return PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=16, static_size=25, gripper_size=21,
                                                   waypoint_head=True, **overrides))


def test_recorded_waypoints_train_the_head_and_the_planner_term_needs_none(tmp_path):
    generate(tmp_path, ["lift_blue_block"], episodes=1, seed=5, workers=1, static_size=50, gripper_size=42,
             progress=False)
    ep = PandaEpisodeDataset(tmp_path)[0]
    assert ep.waypoint.shape == (len(ep), 4)
    data = PandaStepData([ep], 50, 42, Encoder(), with_waypoint=True)
    from sim_bridge.panda.tasks import TASK_NAMES
    assert (data.get_batch([0, 1])["task"] == TASK_NAMES.index("lift_blue_block")).all()  # the task head's label
    model = waypoint_model()
    model.set_normalization(data.compute_stats())
    batch = data.get_batch(np.arange(len(data)))
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss, logs = model(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        first = first or logs["waypoint_cm"]
    assert logs["waypoint_cm"] < 0.5 * first  # the head learns where the expert is going
    planner_term = {k: v for k, v in batch.items() if k != "waypoint"}
    loss, logs = model(planner_term)  # the planner's policy term: the action loss alone
    assert torch.isfinite(loss) and "waypoint_cm" not in logs
    assert model.predict(planner_term).shape == (len(data), 7)  # acting never needs a waypoint


def test_waypoint_checkpoints_round_trip_and_old_data_is_named(tmp_path):
    from tests.test_panda_policy_training import write_dataset

    model = waypoint_model()
    model.set_normalization({"action_mean": torch.zeros(6), "action_std": torch.ones(6),
                             "proprio_mean": torch.zeros(15), "proprio_std": torch.ones(15),
                             "waypoint_mean": torch.tensor([0.5, 0.0, 0.1, 0.0]),
                             "waypoint_std": torch.tensor([0.1, 0.1, 0.05, 1.0])})
    model.save_pretrained(tmp_path / "ckpt")
    loaded = PandaPolicyModel.from_pretrained(tmp_path / "ckpt")
    assert loaded.config.waypoint_head and torch.equal(loaded.waypoint_std, model.waypoint_std)
    b = PandaStepData([e for e in PandaEpisodeDataset(write_dataset(tmp_path / "d"))], 25, 21, Encoder())
    rows = b.get_batch([0, 1])
    assert torch.equal(model.eval().predict(rows), loaded.eval().predict(rows))
    with pytest.raises(ValueError, match=r"predicts waypoints \(waypoint_head\), but 2 episodes have no waypoint.npy"):
        PandaStepData([e for e in PandaEpisodeDataset(tmp_path / "d")], 25, 21, Encoder(), with_waypoint=True)
    with pytest.raises(ValueError, match="waypoint_loss_weight must be >= 0, got -1"):
        PandaPolicyConfig(waypoint_head=True, waypoint_loss_weight=-1)


def test_task_head_learns_to_name_the_task_from_the_latent_alone():
    torch.manual_seed(0)
    model = PandaPolicyModel(PandaPolicyConfig.tiny(latent_dim=16, task_loss_weight=1.0, num_tasks=4))
    g = torch.Generator().manual_seed(1)
    centres = torch.randn(4, 16, generator=g)
    task = torch.arange(32) % 4
    latent = centres[task] + 0.05 * torch.randn(32, 16, generator=g)   # 4 close-by clusters
    batch = {"rgb_static": torch.randint(0, 256, (32, 24, 24, 3), generator=g, dtype=torch.uint8),
             "rgb_gripper": torch.randint(0, 256, (32, 16, 16, 3), generator=g, dtype=torch.uint8),
             "proprio": torch.randn(32, 15, generator=g), "latent": latent,
             "action": torch.cat([torch.zeros(32, 6), torch.ones(32, 1)], 1), "task": task}
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(40):
        loss, logs = model(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert logs["task_acc"] == 1.0
    del batch["task"]
    assert "task_ce" not in model(batch)[1]  # no label (the planner's policy term): the action loss alone
    with pytest.raises(ValueError, match="task_loss_weight must be >= 0, got -0.5"):
        PandaPolicyConfig(task_loss_weight=-0.5)
    with pytest.raises(ValueError, match="num_tasks must be a positive int, got 0"):
        PandaPolicyConfig(num_tasks=0)


def test_action_chunks_are_the_next_actions_and_the_runner_ensembles_them():
    from tests.test_panda_policy_training import write_dataset
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        eps = [e for e in PandaEpisodeDataset(write_dataset(tmp, steps=6))]
        data = PandaStepData(eps, 25, 21, Encoder(), action_chunk=3)
        b = data.get_batch([0, 4, 5, 6])
        a0, a1 = (torch.from_numpy(np.asarray(e.actions)) for e in eps)
        assert torch.equal(b["action_chunk"][0], a0[0:3])
        assert torch.equal(b["action_chunk"][1], a0[[4, 5, 5]])   # past the episode's end: its last action
        assert torch.equal(b["action_chunk"][2], a0[[5, 5, 5]]) and torch.equal(b["action_chunk"][3], a1[0:3])
    torch.manual_seed(0)
    model = PandaPolicyModel(PandaPolicyConfig.tiny(action_chunk=3, chunk_ensemble_decay=0.0))
    runner = PandaPolicyRunner(model, PolicyRunnerConfig(num_threads=0))
    chunks = [np.full((3, 7), v, np.float32) for v in (0.3, -0.6, 0.9)]
    for c in chunks:
        c[:, 6] = np.sign(c[0, 0])
    out = [runner._ensemble(c) for c in chunks]
    np.testing.assert_allclose(out[0][:6], 0.3)
    np.testing.assert_allclose(out[1][:6], (0.3 - 0.6) / 2, atol=1e-6)   # both chunks cover step 2
    np.testing.assert_allclose(out[2][:6], (0.3 - 0.6 + 0.9) / 3, atol=1e-6)
    assert out[1][6] == 1.0   # a tie of votes opens (the sign rule of a single chunk)
    runner.reset()
    np.testing.assert_allclose(runner._ensemble(chunks[1])[:6], -0.6)   # reset forgets the old chunks
    rng = np.random.default_rng(0)
    obs = {"rgb_static": rng.integers(0, 256, (24, 24, 3), dtype=np.uint8),
           "rgb_gripper": rng.integers(0, 256, (16, 16, 3), dtype=np.uint8),
           "proprio": rng.normal(size=15).astype(np.float32)}
    z = rng.normal(size=model.config.latent_dim).astype(np.float32)
    runner.reset()
    first = runner.act(obs, z).action
    assert first.shape == (7,) and np.all(np.abs(first) <= 1.0)
    assert len(runner.act(obs, z).action) == 7 and len(runner._chunks) == 2   # the same instruction: kept
    other = -z   # another instruction (cosine -1 after standardising)
    runner.act(obs, other)
    assert len(runner._chunks) == 1   # a new instruction starts a new ensemble
    assert runner.act(obs, None).held and runner._chunks == []   # a hold breaks the chain of chunks
    planner_term = {"rgb_static": torch.randint(0, 256, (2, 24, 24, 3), dtype=torch.uint8),
                    "rgb_gripper": torch.randint(0, 256, (2, 16, 16, 3), dtype=torch.uint8),
                    "proprio": torch.randn(2, 15), "latent": torch.randn(2, model.config.latent_dim),
                    "action": torch.zeros(2, 7)}
    loss, _ = model(planner_term)
    assert torch.isfinite(loss)   # no chunk in the batch (the planner's term): this step's action alone
