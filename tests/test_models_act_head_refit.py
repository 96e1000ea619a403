"""`lcb train act-head`: only the z_ACT head of a trained planner is fit again."""
from __future__ import annotations

import json

import pytest
import torch

from test_models_train_lcb import TINY_PLANNER, workdir  # noqa: F401  (module fixture)


@pytest.fixture(scope="module")
def saved_planner(workdir, tmp_path_factory):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.modeling_planner import LCBPlanner

    path = tmp_path_factory.mktemp("planner_in")
    torch.manual_seed(0)
    LCBPlanner.build(PlannerConfig(**{**TINY_PLANNER, "llm": workdir["llm"]})).save_pretrained(path)
    return path


def _config(workdir, planner, out, **kw):
    from lcb_ros.training.refit_act_head import RefitActHeadConfig

    return RefitActHeadConfig(**{"planner": str(planner), "data": (workdir["data"],), "out": str(out),
                                 "policy": workdir["policy"], "rows": 12, "batch_size": 4, "threads": 1, **kw})


def test_only_the_head_changes_and_the_refit_planner_loads(workdir, saved_planner, tmp_path):
    from safetensors.torch import load_file

    from lcb_ros.planner.inference import Planner
    from lcb_ros.training.refit_act_head import refit_act_head

    summary = refit_act_head(_config(workdir, saved_planner, tmp_path / "out"))
    old, new = load_file(saved_planner / "planner.safetensors"), load_file(tmp_path / "out" / "planner.safetensors")
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed == {"act_head.weight", "act_head.bias"} and set(old) == set(new)
    adapter_in, adapter_out = (load_file(p / "adapter" / "adapter_model.safetensors")
                               for p in (saved_planner, tmp_path / "out"))
    assert all(torch.equal(adapter_in[k], adapter_out[k]) for k in adapter_in)
    recorded = json.loads((tmp_path / "out" / "head_fit.json").read_text())
    assert recorded["rows"] == summary["rows"] == 12 and "choice_agreement_after" in recorded
    loaded = Planner.from_pretrained(tmp_path / "out")
    assert torch.equal(loaded.model.act_head.weight.detach(), new["act_head.weight"])


def test_slot_weight_zero_is_the_plain_ridge_and_bad_settings_name_the_value(workdir, saved_planner, tmp_path):
    from lcb_ros.training.refit_act_head import refit_act_head

    plain = refit_act_head(_config(workdir, saved_planner, tmp_path / "plain", slot_weight=0.0))
    assert "choice_agreement_after" not in plain and plain["rows"] == 12
    with pytest.raises(ValueError, match="input planner"):
        _config(workdir, saved_planner, saved_planner)
    with pytest.raises(ValueError, match="-1.0"):
        _config(workdir, saved_planner, tmp_path / "x", slot_weight=-1.0)
    with pytest.raises(ValueError, match="'nowhere'"):
        _config(workdir, "nowhere", tmp_path / "x")
