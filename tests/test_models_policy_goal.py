"""The policy's goal head and goal memory: supervision, the anchor convention shared by the trainer
and the runner, re-anchoring on a new instruction, and loading checkpoints saved before them."""
import json

import numpy as np
import pytest
import torch

from lcb_ros.policy import PolicyConfig, PolicyModel, PolicyRunner, PolicyRunnerConfig
from lcb_ros.training.collect import MemoryEpisode
from lcb_ros.training.step_dataset import StepDataset
from test_models_policy import make_batch as policy_batch


def make_batch(cfg, b=4, seed=0):
    """test_models_policy's batch plus the goal head's target."""
    batch = policy_batch(cfg, b=b, seed=seed)
    batch["aux_target"] = 0.3 * torch.rand(b, 4, generator=torch.Generator().manual_seed(seed + 1))
    return batch


def obs(cfg, value):
    return {"rgb": np.full((cfg.image_height, cfg.image_width, 3), value, np.uint8),
            "effector_xy": np.array([0.3, 0.0], np.float32), "effector_target_xy": np.array([0.3, 0.0], np.float32)}


def test_goal_loss_is_added_and_unknown_goals_are_left_out():
    torch.manual_seed(0)
    model = PolicyModel(PolicyConfig.tiny(aux_weight=2.0)).eval()  # no random shift between calls
    batch = make_batch(model.config)
    loss, logs = model(batch)
    plain, plain_logs = model({k: v for k, v in batch.items() if k != "aux_target"})
    assert "aux_mse" not in plain_logs and torch.isclose(loss, plain + 2.0 * logs["aux_mse"])
    assert logs["block_err_cm"] > 0 and logs["goal_err_cm"] > 0
    batch["aux_target"][1:] = float("nan")  # only the first row has a goal
    _, one = model(batch)
    assert np.isfinite(one["aux_mse"]) and one["aux_mse"] != logs["aux_mse"]
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        model(dict(batch, aux_target=torch.zeros(4, 3)))


def test_goal_memory_changes_the_action_and_the_anchor_path_matches_it():
    torch.manual_seed(0)
    model = PolicyModel(PolicyConfig.tiny()).eval()
    batch = make_batch(model.config)
    anchor = make_batch(model.config, seed=1)
    remembered = model.predict_goal({**anchor, "latent": batch["latent"]})
    act = lambda b: model._heads(b)[0]  # normalised actions: an untrained model would only hit the clip
    via_memory = act({**batch, "goal_memory": remembered})
    via_anchor = act({**batch, **{f"anchor_{k}": anchor[k] for k in
                                  ("rgb", "effector_xy", "effector_target_xy", "effector_history")}})
    assert torch.allclose(via_memory, via_anchor, atol=1e-6)
    assert not torch.allclose(act({**batch, "goal_memory": remembered + 0.2}), via_memory)
    # No memory given: the current frame is the instruction's first.
    assert torch.allclose(act(batch), act({**batch, "goal_memory": model.predict_goal(batch)}))


def test_runner_keeps_the_memory_for_one_instruction_and_retakes_it_for_another():
    torch.manual_seed(0)
    cfg = PolicyConfig.tiny()
    model = PolicyModel(cfg)
    runner = PolicyRunner(model, PolicyRunnerConfig(num_threads=0, reanchor_cosine=0.9))
    z_a = np.ones(cfg.latent_dim, np.float32)
    z_b = -z_a
    runner.act(obs(cfg, 40), z_a)
    first = runner.goal_memory
    runner.act(obs(cfg, 200), z_a * 1.01)  # the same instruction re-planned on another frame
    assert np.array_equal(runner.goal_memory, first)
    runner.act(obs(cfg, 200), z_b)  # a new instruction: its first frame is this one
    retaken = runner.goal_memory
    expected = model.predict_goal({"rgb": torch.from_numpy(obs(cfg, 200)["rgb"])[None],
                                   "effector_xy": torch.tensor([[0.3, 0.0]]), "effector_target_xy": torch.tensor([[0.3, 0.0]]),
                                   "effector_history": torch.tensor([[[0.3, 0.0]] * cfg.history_length]),
                                   "latent": torch.from_numpy(z_b)[None]})[0].numpy()
    assert not np.array_equal(retaken, first) and np.allclose(retaken, expected, atol=1e-6)
    runner.reset()
    assert runner.goal_memory is None
    with pytest.raises(ValueError, match="1.5"):
        PolicyRunnerConfig(reanchor_cosine=1.5)
    with pytest.raises(ValueError, match="aux_dim=0"):
        PolicyConfig.tiny(aux_dim=0, num_block_slots=0)  # goal memory needs the goal head


def test_a_runner_recording_goals_acts_the_same_and_keeps_the_points_it_acted_on():
    torch.manual_seed(0)
    cfg = PolicyConfig.tiny(action_head_input="goal", goal_memory=False)
    model = PolicyModel(cfg)
    plain, recording = (PolicyRunner(model, PolicyRunnerConfig(num_threads=0, record_goal=r)) for r in (False, True))
    z = np.ones(cfg.latent_dim, np.float32)
    for value in (40, 200):
        a, b = plain.act(obs(cfg, value), z), recording.act(obs(cfg, value), z)
        assert np.allclose(a.action, b.action, atol=1e-6) and plain.last_goal is None
    expected = model.predict_goal({"rgb": torch.from_numpy(obs(cfg, 200)["rgb"])[None],
                                   "effector_xy": torch.tensor([[0.3, 0.0]]), "effector_target_xy": torch.tensor([[0.3, 0.0]]),
                                   "effector_history": torch.tensor([[[0.3, 0.0]] * cfg.history_length]),
                                   "latent": torch.from_numpy(z)[None]})[0].numpy()
    assert np.allclose(recording.last_goal, expected, atol=1e-6)
    given = np.array([0.3, 0.1, 0.4, -0.2], np.float32)          # a given goal is what the head acts on
    recording.act(obs(cfg, 200), z, goal=given)
    assert np.allclose(recording.last_goal, given)
    recording.reset()
    assert recording.last_goal is None


def test_anchor_rows_are_the_first_step_of_each_instruction_run():
    def episode(instructions):
        t = len(instructions)
        return MemoryEpisode(rgb=np.arange(t, dtype=np.uint8)[:, None, None, None].repeat(24, 1).repeat(32, 2).repeat(3, 3),
                             actions=np.zeros((t, 2), np.float32), effector_xy=np.arange(2 * t, dtype=np.float32).reshape(t, 2),
                             effector_target_xy=np.zeros((t, 2), np.float32), instruction="x",
                             low_level_instructions=instructions, stages=["regular"] * t, family="sort", seed=0,
                             success=True, goal_xy=np.zeros((t, 4), np.float32))

    ds = StepDataset([episode(["a", "a", "b", "b", "b"]), episode(["b", "b"])], anchors=True, history_length=2)
    assert ds.anchor_rows.tolist() == [0, 0, 2, 2, 2, 5, 5]
    batch = ds.get_batch([4, 6])
    assert batch["anchor_rgb"][:, 0, 0, 0].tolist() == [2, 0]  # frame index 2 of episode 0, 0 of episode 1
    assert torch.equal(batch["anchor_effector_xy"], ds.effector_xy[[2, 5]])
    assert "aux_target" in batch and "anchor_rgb" not in StepDataset([episode(["a"])]).get_batch([0])


def test_a_checkpoint_saved_before_the_goal_head_loads_as_it_was(tmp_path):
    old = PolicyConfig.tiny(conv_strides=(2, 2), coord_channels=False, aux_dim=0, goal_memory=False,
                            num_block_slots=0).to_dict()
    for key in ("conv_strides", "coord_channels", "aux_dim", "aux_weight", "goal_memory", "num_queries",
                "num_block_slots", "slot_weight"):
        old.pop(key)
    (tmp_path / "config.json").write_text(json.dumps(old))
    loaded = PolicyConfig.load(tmp_path)
    assert loaded.conv_strides == (2, 2) and not loaded.coord_channels and loaded.aux_dim == 0
    assert PolicyModel(loaded).aux_head is None


def test_expert_goal_points_name_the_moved_block_and_its_goal():
    from sim_bridge.experts import goal_points, make_expert
    from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig

    env = PushingEnv(PushingEnvConfig(num_blocks=4))
    try:
        env.reset(seed=3, family="block_to_block")
        expert = make_expert("block_to_block")
        expert.reset(env)
        g = goal_points(expert, env)
        state = env.state()
        assert np.allclose(g[:2], state.xy(env.task.block)) and np.allclose(g[2:], env.task.target_xy(state))
    finally:
        env.close()


def test_block_slots_are_supervised_and_the_moved_block_choice_is_scored():
    from lcb_ros.policy.block_slots import slot_losses

    slots = torch.zeros(2, 8, 2, requires_grad=True)
    blocks = torch.arange(16.0).view(1, 8, 2).repeat(2, 1, 1) / 10
    blocks[1, 4:] = float("nan")  # a 4-block table: absent blocks are not targets
    logits = torch.zeros(2, 2, 8)
    logits[0, 0, 3] = 5.0  # sample 0 picks block 3; the expert moves block 3
    moved = torch.stack([blocks[0, 3], blocks[1, 1]])
    loss, logs = slot_losses(slots, logits, blocks, moved)
    present = blocks[torch.isfinite(blocks).all(-1)]
    assert torch.isclose(torch.tensor(logs["slot_mse"]), (present ** 2).mean())
    assert logs["select_acc"] == 0.5  # sample 1 has flat logits: argmax 0, the expert moved block 1
    loss.backward()
    assert slots.grad[1, 4:].abs().sum() == 0 and slots.grad[0].abs().sum() > 0
    # In the model: slot terms appear in the logs when the batch carries the blocks.
    torch.manual_seed(0)
    model = PolicyModel(PolicyConfig.tiny()).eval()
    batch = make_batch(model.config)
    batch["blocks_target"] = 0.3 * torch.rand(4, 8, 2)
    _, logs = model(batch)
    assert {"slot_mse", "slot_err_cm", "select_acc", "select_ce"} <= set(logs)
    with pytest.raises(ValueError, match=r"\(4, 7, 2\)"):
        model(dict(batch, blocks_target=torch.zeros(4, 7, 2)))


def test_goal_box_clamps_the_goal_point_the_head_reads_and_is_set_by_a_command(tmp_path):
    from lcb_ros.cli import main as lcb_main
    from lcb_ros.policy.configure import configure_policy

    torch.manual_seed(0)
    cfg = PolicyConfig.tiny(action_head_input="goal", goal_memory=False)
    model = PolicyModel(cfg).eval()
    model.save_pretrained(tmp_path / "policy")
    box = [[0.2, 0.55], [-0.25, 0.25]]
    assert lcb_main(["train", "configure-policy", "--policy", str(tmp_path / "policy"), "--out", str(tmp_path / "boxed"),
                     "--set", f"goal_box={json.dumps(box)}"]) == 0
    boxed = PolicyModel.from_pretrained(tmp_path / "boxed")
    assert boxed.config.goal_box == box and boxed.config.notes["configured"] == [
        {"from": str(tmp_path / "policy"), "set": {"goal_box": box}}]
    assert all(torch.equal(a, b) for a, b in zip(model.state_dict().values(), boxed.state_dict().values()))
    batch = make_batch(cfg, b=3)
    head = lambda m, goal: m._heads(dict(batch, goal_override=torch.tensor([goal] * 3)))[0]  # noqa: E731 (unclipped)
    inside, beyond, box_corner = [0.3, 0.1, 0.4, -0.2], [0.3, 0.1, 0.1, -0.3], [0.3, 0.1, 0.2, -0.25]
    with torch.no_grad():
        assert torch.allclose(head(model, inside), head(boxed, inside))              # inside: untouched
        assert not torch.allclose(head(model, beyond), head(boxed, beyond))          # past the corner: clamped
        assert torch.allclose(head(boxed, beyond), head(model, box_corner), atol=1e-6)  # ... onto the box
    # configured again: both changes are on record, in order
    configure_policy(tmp_path / "boxed", tmp_path / "again", {"goal_reached_radius": 0.04})
    again = PolicyModel.from_pretrained(tmp_path / "again").config
    assert again.goal_box == box and again.goal_reached_radius == 0.04
    assert [r["set"] for r in again.notes["configured"]] == [{"goal_box": box}, {"goal_reached_radius": 0.04}]


@pytest.mark.parametrize("changes, named", [
    ({"goal_box": [[0.5, 0.2], [-0.25, 0.25]]}, r"min < max, got \[\[0.5, 0.2\]"),
    ({"goal_box": "top"}, "'top'"),
    ({"hidden_dim": 64}, "change the network's shape"),
    ({"no_such_field": 1}, "no_such_field"),
])
def test_configure_policy_refuses_what_it_cannot_keep_and_names_it(tmp_path, changes, named):
    from lcb_ros.policy.configure import configure_policy

    PolicyModel(PolicyConfig.tiny(action_head_input="goal", goal_memory=False)).save_pretrained(tmp_path / "policy")
    with pytest.raises(ValueError, match=named):
        configure_policy(tmp_path / "policy", tmp_path / "out", changes)
    with pytest.raises(ValueError, match="action_head_input='goal'"):
        PolicyConfig.tiny(goal_box=[[0.2, 0.55], [-0.25, 0.25]])


def test_runner_says_when_the_block_point_is_within_the_radius_of_the_boxed_goal_and_keeps_acting():
    torch.manual_seed(0)
    box = [[0.2, 0.55], [-0.25, 0.25]]
    cfg = PolicyConfig.tiny(action_head_input="goal", goal_memory=False, goal_box=box, goal_reached_radius=0.02)
    runner = PolicyRunner(PolicyModel(cfg), PolicyRunnerConfig(num_threads=0))
    plain = PolicyRunner(PolicyModel(PolicyConfig.tiny(action_head_input="goal", goal_memory=False, goal_box=box)),
                         PolicyRunnerConfig(num_threads=0))
    plain.model.load_state_dict(runner.model.state_dict())
    z = np.ones(cfg.latent_dim, np.float32)
    near, far = [0.40, 0.10, 0.41, 0.10], [0.30, 0.10, 0.40, 0.10]
    # the goal point is beyond the box; the block waits at the box corner the controller aims at
    past_edge = [0.545, -0.245, 0.60, -0.30]
    for goal, reached in ((near, True), (far, False), (past_edge, True)):
        result, same = runner.act(obs(cfg, 100), z, goal=goal), plain.act(obs(cfg, 100), z, goal=goal)
        assert (result.goal_reached, result.held, result.reason) == (reached, False, "ok"), goal
        assert np.array_equal(result.action, same.action) and not same.goal_reached   # off: never
    assert not runner.goal_reached(np.array(past_edge, np.float32) + [0, 0.03, 0, 0])
    assert not runner.act(obs(cfg, 100), None, goal=near).goal_reached               # held: no goal seen


@pytest.mark.parametrize("overrides, named", [
    ({"goal_reached_radius": -0.01}, "-0.01"),
    ({"goal_reached_radius": float("nan")}, "nan"),
    ({"goal_reached_radius": 0.02, "aux_dim": 0, "goal_memory": False}, "aux_dim=0"),
])
def test_goal_reached_radius_refuses_bad_values_naming_them(overrides, named):
    with pytest.raises(ValueError, match=named):
        PolicyConfig.tiny(**overrides)
