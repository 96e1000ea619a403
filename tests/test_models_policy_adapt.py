"""`lcb train adapt-policy`: the policy learns to read a frozen planner's z_ACT; its controller stays."""
import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lcb_ros.policy import PolicyConfig, PolicyModel
from lcb_ros.training.adapt_policy import AdaptPolicyConfig, adapt_policy, planner_latents


class RecordingPlanner:
    """A planner double: every plan gets its own z_ACT (seeded by the call count); records each plan.
    Frames whose first pixel is 0 get no <ACT> (no latent), like a planner that only chats."""

    latent_dim = 384
    config = SimpleNamespace(sort_previous_step=True)

    def __init__(self):
        self.calls = []

    def plan(self, image, conversation, mode="short"):
        content = conversation[-1]["content"]
        self.calls.append((float(np.asarray(image).mean()), content, mode))
        if np.asarray(image).flat[0] == 0:
            return SimpleNamespace(text="I can't see that.", z_act=None)
        rng = np.random.default_rng(len(self.calls))
        z = rng.standard_normal(self.latent_dim).astype(np.float32)
        return SimpleNamespace(text="Sure, <ACT>.", z_act=z / np.linalg.norm(z))


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from sim_bridge.dataset import generate

    root = tmp_path_factory.mktemp("demos")
    generate(root, ["block_to_block"], 2, 21, workers=1, image_size=(32, 24), progress=False, routes="named")
    return root


def steps_of(root, encoder=None):
    from sim_bridge.dataset import EpisodeDataset
    from lcb_ros.training.step_dataset import StepDataset, StepDatasetConfig

    ds = EpisodeDataset(root)
    return StepDataset([ds[i] for i in range(len(ds))], StepDatasetConfig(history_length=2, preload=True),
                       encoder=encoder)


def test_latents_are_planned_every_replan_period_with_the_runtimes_conversation(demos):
    from lcb_ros.chat_data import request_message
    from lcb_ros.text_encoder import TextEncoder

    steps = steps_of(demos, TextEncoder.load())
    planner = RecordingPlanner()
    z = planner_latents(planner, steps, replan_every=5, progress=False)
    lengths = [len(ep.actions) for ep in steps._eps]
    assert len(planner.calls) == sum(-(-n // 5) for n in lengths) and z.shape == (len(steps), 384)
    first = steps._eps[0]
    assert planner.calls[0][1] == request_message(first.family, first.instruction, None)
    assert planner.calls[1][1] == request_message(first.family, first.instruction, "Sure, <ACT>.")
    for j, n in enumerate(lengths):
        rows = z[steps._start[j]:steps._start[j] + n]
        for t in range(n):   # every step holds the latent of the last plan at or before it
            np.testing.assert_array_equal(rows[t], rows[t - t % 5])
        if n > 5:
            assert not np.array_equal(rows[0], rows[5])


def test_adaptation_changes_all_but_the_controller_and_fits_the_planners_latents(tmp_path, demos):
    torch.manual_seed(0)
    before = PolicyModel(PolicyConfig.tiny(latent_dim=384, action_head_input="goal", goal_memory=False))
    before.set_normalization(steps_of(demos).compute_stats())
    before.save_pretrained(tmp_path / "policy")
    cfg = AdaptPolicyConfig(policy=str(tmp_path / "policy"), data=(str(demos),), out=str(tmp_path / "adapted"),
                            steps=40, batch_size=16, lr=3e-3, warmup_steps=2, replan_every=10, log_every=20,
                            threads=1)
    planner = RecordingPlanner()
    summary = adapt_policy(cfg, planner=planner)
    after = PolicyModel.from_pretrained(tmp_path / "adapted")
    old, new = before.state_dict(), after.state_dict()
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed and not any(k.startswith("head.") or k.endswith(("_mean", "_std")) for k in changed)
    assert after.config.notes["adapted"]["steps"] == 40 and summary["planned_rows"] == summary["rows"]

    # the goal loss on z_ACT-conditioned rows (what LCB feeds the policy) went down
    from safetensors.torch import load_file
    z = load_file(tmp_path / "adapted" / "planner_latents.safetensors")["latents"]
    steps = steps_of(demos)
    batch = steps.get_batch(np.arange(len(steps)))
    batch["latent"] = z
    loss = {name: m.eval()(dict(batch))[1]["aux_mse"] for name, m in (("before", before), ("after", after))}
    assert loss["after"] < loss["before"]
    # a second run re-uses the cached latents instead of planning again
    calls = len(planner.calls)
    adapt_policy(AdaptPolicyConfig(**{**cfg.__dict__, "steps": 2}), planner=planner)
    assert len(planner.calls) == calls
    log = [json.loads(line) for line in (tmp_path / "adapted" / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [2]


def test_bad_settings_are_refused_naming_the_value(tmp_path, demos):
    PolicyModel(PolicyConfig.tiny(latent_dim=384)).save_pretrained(tmp_path / "p")
    ok = dict(policy=str(tmp_path / "p"), data=(str(demos),), out=str(tmp_path / "o"))
    with pytest.raises(ValueError, match="1.5"):
        AdaptPolicyConfig(**ok, planner_share=1.5)
    with pytest.raises(ValueError, match="nowhere"):
        AdaptPolicyConfig(**{**ok, "data": ("nowhere",)})
    with pytest.raises(ValueError, match="input policy"):
        AdaptPolicyConfig(**{**ok, "out": str(tmp_path / "p")})
    with pytest.raises(ValueError, match="no <ACT>"):
        adapt_policy(AdaptPolicyConfig(**ok, steps=1), planner=SimpleNamespace(
            latent_dim=384, config=RecordingPlanner.config,
            plan=lambda *a, **k: SimpleNamespace(text="hello", z_act=None)))
