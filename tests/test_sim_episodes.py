"""Whole episodes: resets are never solved, experts work, stage labels, datasets, CLI."""
import json
import os
import re

import numpy as np
import pytest

from sim_bridge import constants as C
from sim_bridge.oracle import run_expert_episode
from sim_bridge.pushing_env import PushingEnv, PushingEnvConfig


@pytest.fixture(scope="module")
def fast_env():
    e = PushingEnv(PushingEnvConfig(num_blocks=8, render=False))
    yield e
    e.close()


@pytest.mark.parametrize("family", C.FAMILIES)
def test_reset_is_never_solved_and_instruction_names_blocks(fast_env, family):
    for seed in range(15):
        fast_env.reset(seed=seed, family=family)
        _, success = fast_env.task.reward(fast_env.state())
        assert not success, (family, seed)
        text = fast_env.task_info.instruction
        if family in C.BASIC_FAMILIES:  # 8 blocks: every colour and shape twice -> full names only
            named = fast_env.task_info.goal["block"]
            assert named in text, (text, named)


@pytest.mark.parametrize("family", C.BASIC_FAMILIES + ("reasoning",))
def test_expert_solves_family(fast_env, family):
    wins = sum(run_expert_episode(fast_env, family, seed).success for seed in range(3))
    assert wins >= 2, family


def test_four_block_set_uses_short_names_sometimes():
    env = PushingEnv(PushingEnvConfig(num_blocks=4, render=False))
    texts = []
    for seed in range(30):
        env.reset(seed=seed, family="point_to_block")
        texts.append(env.task_info.instruction)
    env.close()
    assert any(re.search(r"the (red|blue|green|yellow) block", t) for t in texts)
    assert any(re.search(r"the (moon|cube|star|pentagon)$", t) for t in texts)


def test_sort_episode_stages_and_subgoals(fast_env):
    rec = run_expert_episode(fast_env, "sort", 1, record=True)
    assert rec.success
    assert rec.stages[0] == "start" and "transition" in rec.stages
    assert set(rec.stages) <= {"start", "regular", "transition", "stop"}
    ordered = rec.low_level_instructions_ordered
    seen = [s for i, s in enumerate(rec.low_level_instructions) if i == 0 or s != rec.low_level_instructions[i - 1]]
    assert seen[0] == ordered[0] and all(s in ordered for s in seen)
    assert rec.steps <= rec.task_goal["step_budget"]


def test_sort_expert_pushes_the_block_its_instruction_names(fast_env):
    # A demonstration frame whose instruction names one block while the expert moves another
    # teaches the policy (and z_ACT) the wrong meaning of that instruction. Failed episodes are
    # not training data (a block pushed beyond reach stays named while the expert sorts the rest).
    # Sort names every block, so both route modes plan the same routes: one run covers them.
    recs = [run_expert_episode(fast_env, "sort", seed, record=True) for seed in range(4)]
    assert sum(r.success for r in recs) >= 3
    for seed, rec in enumerate(recs):
        if not rec.success:
            continue
        for t, (goal, blocks, text) in enumerate(zip(rec.goal_xy, rec.blocks_xy, rec.low_level_instructions)):
            if not np.isfinite(goal).all():
                continue
            named = next(i for i, n in enumerate(C.BLOCKS_8) if f"the {n} to" in text)
            assert np.array_equal(blocks[named], goal[:2]), f"seed {seed} frame {t}: {text!r}"


def test_dataset_roundtrip_and_resume(tmp_path):
    from sim_bridge.dataset import EpisodeDataset, generate

    stats = generate(tmp_path, ["point_to_block"], 3, 5, workers=1, image_size=(32, 18), progress=False)
    assert stats["written"] == 3 and stats["skipped"] == 0
    (tmp_path / "point_to_block" / ".tmp_ep_000008_123").mkdir()  # a half episode of a killed run
    again = generate(tmp_path, ["point_to_block"], 4, 5, workers=1, image_size=(32, 18), progress=False)
    assert again["written"] == 1 and again["skipped"] == 3
    ds = EpisodeDataset(tmp_path, successful_only=False)
    assert len(ds) == 4
    open_before = len(os.listdir("/proc/self/fd"))
    episodes = [ds[i] for i in range(len(ds))]
    # held episodes keep no file open (thousands of mapped arrays exhausted the open-file limit)
    assert len(os.listdir("/proc/self/fd")) == open_before
    ep = episodes[2]
    assert ep.rgb.shape[1:] == (18, 32, 3) and ep.rgb.dtype == np.uint8 and len(ep.rgb) == len(ep)
    frames = np.asarray(ep.rgb)
    assert frames.shape == ep.rgb.shape and np.array_equal(ep.rgb[1], frames[1])
    assert np.array_equal(ep.rgb[1:3], frames[1:3])
    assert ep.actions.shape == (len(ep), 2) and ep.effector_xy.shape == (len(ep), 2)
    assert len(ep.low_level_instructions) == len(ep.stages) == len(ep)
    # the policy's training targets: the moved block + its goal, and every block of the 8-block set
    assert ep.goal_xy.shape == (len(ep), 4) and ep.blocks_xy.shape == (len(ep), 8, 2)
    assert np.isfinite(ep.blocks_xy).all() and ep.meta["expert_routes"] == "all"
    assert ep.family == "point_to_block" and ep.seed == 7 and ep.stages[0] == "start"
    index = ds.step_index()
    assert index.shape == (ds.num_steps, 2) and index[-1, 0] == 3
    # the stored episode replays the expert of the same seed
    env = PushingEnv(PushingEnvConfig(render=False))
    rec = run_expert_episode(env, "point_to_block", 7, record=True)
    np.testing.assert_allclose(ep.actions, np.stack(rec.actions))
    assert ep.instruction == rec.instruction
    with pytest.raises(IndexError):
        ds[4]
    assert not list(tmp_path.glob("*/.tmp_*"))


def test_cli_oracle_json_and_unknown_family(tmp_path, capsys):
    from lcb_ros.cli import main

    out = tmp_path / "o.json"
    assert main(["sim", "oracle", "--family", "point_to_block", "--episodes", "2", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert set(data["point_to_block"]) == {"episodes", "successes", "success_rate", "mean_steps"}
    assert data["point_to_block"]["episodes"] == 2
    assert main(["sim", "oracle", "--family", "fly", "--episodes", "1"]) == 2
    assert "block_to_block" in capsys.readouterr().out


def test_cli_render_png(tmp_path):
    from PIL import Image

    from lcb_ros.cli import main

    out = tmp_path / "ep.png"
    assert main(["sim", "render", "--family", "point_to_block", "--seed", "0", "--out", str(out)]) == 0
    im = Image.open(out)
    assert im.height > C.IMAGE_HEIGHT and im.width >= 2 * C.IMAGE_WIDTH
    banner = np.asarray(im.convert("RGB"))[: im.height - C.IMAGE_HEIGHT]
    assert (banner > 200).any()  # the instruction is written above the frames


def test_render_gif_has_every_step(tmp_path):
    from PIL import Image

    from sim_bridge.render import save_episode

    env = PushingEnv(PushingEnvConfig())
    rec = run_expert_episode(env, "point_to_block", 1, record=True)
    gif = Image.open(save_episode(rec, tmp_path / "ep.gif"))
    assert gif.n_frames == rec.steps + 1
    with pytest.raises(ValueError, match="ep.jpg"):
        save_episode(rec, tmp_path / "ep.jpg")


def test_action_noise_is_seeded_and_keeps_clean_labels(fast_env):
    clean = run_expert_episode(fast_env, "block_to_block", 4, record=True)
    noisy = run_expert_episode(fast_env, "block_to_block", 4, record=True, action_noise=0.005)
    again = run_expert_episode(fast_env, "block_to_block", 4, record=True, action_noise=0.005)
    np.testing.assert_array_equal(np.stack(noisy.actions), np.stack(again.actions))
    assert noisy.instruction == clean.instruction
    targets = np.stack(noisy.effector_target_xy)
    executed = np.diff(targets, axis=0)  # what the env actually received (until board clipping)
    labels = np.stack(noisy.actions)[: len(executed)]
    assert np.abs(executed - labels).max() > 1e-3  # noise was executed, labels stayed the expert's
    with pytest.raises(ValueError, match="nan"):
        run_expert_episode(fast_env, "block_to_block", 4, action_noise=float("nan"))


def test_parallel_workers_write_the_same_episodes(tmp_path):
    from sim_bridge.dataset import EpisodeDataset, generate

    generate(tmp_path / "one", ["point_to_block"], 2, 0, workers=1, image_size=(32, 18), progress=False)
    stats = generate(tmp_path / "two", ["point_to_block"], 2, 0, workers=2, image_size=(32, 18), progress=False)
    assert stats["written"] == 2
    one, two = EpisodeDataset(tmp_path / "one"), EpisodeDataset(tmp_path / "two")
    assert len(one) == len(two) == 2
    for a, b in zip(one, two):  # determinism holds across processes
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rgb, b.rgb)


def test_expert_pushes_around_a_block_in_the_way():
    from sim_bridge.experts import make_expert

    env = PushingEnv(PushingEnvConfig(render=False))
    blocks = {"red moon": (0.38, -0.15), "blue cube": (0.38, 0.15), "green cube": (0.38, 0.0),
              "red pentagon": (0.20, -0.27), "blue moon": (0.20, 0.27), "green star": (0.58, -0.27),
              "yellow star": (0.58, 0.27), "yellow pentagon": (0.20, 0.0)}
    for seed in range(300):  # find the seed whose goal is red moon -> blue cube
        env.reset_scene(blocks, (0.47, -0.05), "block_to_block", seed=seed)
        if (env.task.block, env.task.other) == ("red moon", "blue cube"):
            break
    else:
        pytest.fail("no seed picked the pair")
    start = env.block_positions()["green cube"]
    expert = make_expert("block_to_block")
    expert.reset(env)
    done, info = False, {}
    while not done:
        _, _, done, info = env.step(expert.act(env))
    assert info["success"]
    moved = np.linalg.norm(np.subtract(env.block_positions()["green cube"], start))
    assert moved < 0.02, moved  # went around the block in the way, not through it
    with pytest.raises(ValueError, match="exactly"):
        env.reset_scene({"red moon": (0.3, 0.0)}, (0.4, 0.0), "block_to_block")
    env.close()


def test_named_routes_ignore_bystanders_and_all_routes_do_not():
    """routes="named" (what the policy imitates) plans around the blocks the task names only."""
    from sim_bridge.experts import make_expert

    env = PushingEnv(PushingEnvConfig(render=False))
    base = {"red moon": (0.38, -0.15), "blue cube": (0.38, 0.15), "green cube": (0.38, 0.0),
            "red pentagon": (0.20, -0.27), "blue moon": (0.20, 0.27), "green star": (0.58, -0.27),
            "yellow star": (0.58, 0.27), "yellow pentagon": (0.20, 0.0)}
    moved = dict(base, **{"green cube": (0.56, 0.0)})  # the bystander out of the way

    def first_actions(blocks):
        for seed in range(300):
            env.reset_scene(blocks, (0.47, -0.05), "block_to_block", seed=seed)
            if (env.task.block, env.task.other) == ("red moon", "blue cube"):
                break
        out = {}
        for routes in ("all", "named"):
            expert = make_expert("block_to_block", routes)
            expert.reset(env)
            out[routes] = [expert.act(env)]
            for _ in range(3):  # a few steps along the same (executed "named") path
                env.step(out[routes][-1] if routes == "named" else np.zeros(2, np.float32))
                out[routes].append(expert.act(env))
            env.reset_scene(blocks, (0.47, -0.05), "block_to_block", seed=seed)
        return out

    a, b = first_actions(base), first_actions(moved)
    np.testing.assert_allclose(np.stack(a["named"]), np.stack(b["named"]), atol=1e-6)
    assert not np.allclose(np.stack(a["all"]), np.stack(b["all"]), atol=1e-4)
    with pytest.raises(ValueError, match="bogus"):
        make_expert("block_to_block", "bogus")
    env.close()
