"""Panda demonstrations: written atomically in the documented layout, read back (no file held open), resumed."""
import json
import os

import numpy as np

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
