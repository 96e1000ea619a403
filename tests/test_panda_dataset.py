"""Panda demonstrations: written atomically in the documented layout, read back (no file held open), resumed."""
import json
import os

import numpy as np
import pytest

from sim_bridge.panda.dataset import PandaEpisodeDataset, episode_dir, generate


def test_generate_read_and_resume(tmp_path):
    stats = generate(tmp_path, ["turn_on_led"], episodes=1, seed=4, workers=1, static_size=50,
                     gripper_size=32, progress=False)
    assert stats["written"] == 1 and stats["successes"] == 1
    meta = json.loads((episode_dir(tmp_path, "turn_on_led", 4) / "meta.json").read_text())
    assert meta["robot"] == "panda" and meta["category"] == "led" and meta["steps"] == stats["steps"]
    ds = PandaEpisodeDataset(tmp_path)
    ep = ds[0]
    T = len(ep)
    assert T == meta["steps"] and ep.rgb_static.shape == (T, 50, 50, 3) and ep.rgb_gripper.shape == (T, 32, 32, 3)
    assert ep.actions.shape == (T, 7) and ep.proprio.shape == (T, 15)
    open_before = len(os.listdir("/proc/self/fd"))
    held = [ds[i] for i in range(len(ds))]
    assert len(os.listdir("/proc/self/fd")) == open_before  # held episodes keep no file open
    assert np.array_equal(held[0].rgb_static[2], np.asarray(ep.rgb_static)[2])
    assert np.all(np.abs(ep.actions) <= 1.0) and set(np.unique(ep.actions[:, 6])) <= {-1.0, 1.0}
    assert ep.stages[0] == "start" and len(ep.low_level_instructions) == T
    assert ds.step_index().shape == (T, 2)
    again = generate(tmp_path, ["turn_on_led"], episodes=1, seed=4, workers=1, progress=False)
    assert again["written"] == 0 and again["skipped"] == 1


def test_dart_noise_moves_the_arm_but_the_labels_stay_the_experts(monkeypatch):
    from sim_bridge.panda.env import PandaEnv, PandaEnvConfig
    from sim_bridge.panda.oracle import NOISE_MIN_INPUT, PandaEpisodeRecord, play_expert

    env = PandaEnv(PandaEnvConfig(render=False))
    executed = []
    step = env.step
    monkeypatch.setattr(env, "step", lambda a: (executed.append(np.array(a)), step(a))[1])
    try:
        runs = []
        for _ in range(2):  # same seed, same noise, same episode
            executed.clear()
            obs = env.reset(seed=3, task="move_slider_left")
            rec = PandaEpisodeRecord("move_slider_left", 3, env.task_info.instruction)
            rec.success, rec.steps, _ = play_expert(env, obs, rec, 0.2, np.random.default_rng(3))
            runs.append((rec, np.stack(executed)))
        with pytest.raises(ValueError, match="-0.1"):
            play_expert(env, env.reset(seed=3, task="turn_on_led"), None, -0.1, np.random.default_rng(0))
    finally:
        env.close()
    (rec, done), (rec2, _) = runs
    labels = np.stack(rec.actions)
    assert rec.success and rec.action_noise == 0.2 and np.array_equal(labels, np.stack(rec2.actions))
    fast = np.abs(labels[:, :6]).max(axis=1) >= NOISE_MIN_INPUT
    assert fast.sum() > 10 and (~fast).sum() > 0
    assert np.array_equal(done[~fast], labels[~fast])  # grips, settles and final approaches are clean
    noise = done[fast, :6] - labels[fast, :6]
    assert 0.1 < noise.std() < 0.3 and np.array_equal(done[:, 6], labels[:, 6])  # the gripper is never noised
