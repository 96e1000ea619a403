"""A planner checkpoint loaded with a larger LoRA (`--init DIR --planner '{"lora_r": ...}'`): the
adapter really is the larger one, it computes what the saved one did, and it trains."""
from __future__ import annotations

import json

import pytest
import torch

from conftest_planner import make_tiny_llm_dir, tiny_planner_config

CONVERSATION = [{"role": "user", "content": "Can you push the red moon to the blue cube?"},
                {"role": "assistant", "content": "Sure, I will push the red moon to the blue cube <ACT>."}]
ALL_TARGETS = ["q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj"]


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A tiny planner (r = 4 on q/v) whose LoRA B matrices are non-zero, saved; and its batch."""
    from lcb_ros.planner.modeling_planner import LCBPlanner
    from lcb_ros.planner.prompting import pad_batch, training_example

    root = tmp_path_factory.mktemp("widen")
    torch.manual_seed(0)
    planner = LCBPlanner.build(tiny_planner_config(make_tiny_llm_dir(root / "llm")))
    with torch.no_grad():  # as after training: B = 0 would make any widening look exact
        for name, param in planner.llm.named_parameters():
            if ".lora_B." in name or "trainable_tokens_delta" in name:
                param.normal_(0, 0.05)
    planner.save_pretrained(root / "ckpt")
    cfg = planner.config
    batch = pad_batch([training_example(planner.tokenizer, cfg.system_prompt("full"), CONVERSATION,
                                        cfg.num_image_tokens, cfg.max_prompt_tokens)], planner.tokenizer.pad_token_id)
    return root / "ckpt", batch, torch.rand(1, 3, 18, 32)


def _outputs(planner, batch, images):
    with torch.no_grad():
        return planner(batch["input_ids"], batch["attention_mask"], images)


def test_widened_adapter_has_the_new_rank_and_modules_and_computes_the_same(saved):
    from lcb_ros.planner.modeling_planner import LCBPlanner

    ckpt, batch, images = saved
    before = _outputs(LCBPlanner.from_pretrained(ckpt), batch, images)
    wide = LCBPlanner.from_pretrained(ckpt, config_overrides={"lora_r": 8, "lora_alpha": 32,
                                                              "lora_targets": ALL_TARGETS})
    shapes = {n: tuple(p.shape) for n, p in wide.llm.named_parameters() if ".lora_A." in n}
    assert any("mlp.down_proj" in n for n in shapes) and any("self_attn.o_proj" in n for n in shapes)
    assert {s[0] for s in shapes.values()} == {8}
    after = _outputs(wide, batch, images)
    torch.testing.assert_close(after["logits"], before["logits"], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(after["z_act"], before["z_act"], atol=1e-5, rtol=1e-5)


def test_widened_adapter_trains_and_saves_as_the_larger_one(saved, tmp_path):
    from lcb_ros.planner.modeling_planner import LCBPlanner

    ckpt, batch, images = saved
    wide = LCBPlanner.from_pretrained(ckpt, config_overrides={"lora_r": 8, "lora_targets": ALL_TARGETS})
    new_b = [p for n, p in wide.llm.named_parameters() if "mlp.up_proj.lora_B." in n]
    assert new_b and all(p.requires_grad and not p.any() for p in new_b)  # identity until it trains
    loss = wide(batch["input_ids"], batch["attention_mask"], images, batch["labels"])["lm_loss"]
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in new_b)
    wide.save_pretrained(tmp_path / "wide")
    adapter = json.loads((tmp_path / "wide" / "adapter" / "adapter_config.json").read_text())
    assert adapter["r"] == 8 and sorted(adapter["target_modules"]) == sorted(ALL_TARGETS)
    again = LCBPlanner.from_pretrained(tmp_path / "wide")  # the saved config and adapter agree
    assert again.config.lora_r == 8 and sorted(again.config.lora_targets) == sorted(ALL_TARGETS)


@pytest.mark.parametrize("overrides, bad", [({"lora_r": 2}, "lora_r=2"),
                                            ({"lora_targets": ["q_proj"]}, r"drops the saved adapter's modules \['v_proj'\]")])
def test_narrowing_a_saved_adapter_is_refused_by_value(saved, overrides, bad):
    from lcb_ros.planner.modeling_planner import LCBPlanner

    with pytest.raises(ValueError, match=bad):
        LCBPlanner.from_pretrained(saved[0], config_overrides=overrides)
