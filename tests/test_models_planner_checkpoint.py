"""The shipped planner checkpoint: complete, small, no embedding matrix, and consistent with the
real tokenizer (loading the full base LLM is left to benchmarks: it takes ~25 s the first time)."""
from __future__ import annotations

import json

from conftest_planner import make_tiny_llm_dir  # noqa: F401  (sets HF_HUB_OFFLINE)


def test_shipped_planner_checkpoint_is_complete_and_small():
    from safetensors import safe_open
    from transformers import AutoTokenizer

    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.inference import DEFAULT_PLANNER_DIR
    from lcb_ros.planner.llm_loading import default_tokenizer_dir
    from lcb_ros.planner.tokens import add_planner_tokens

    d = DEFAULT_PLANNER_DIR
    config = PlannerConfig.load(d / "config.json")
    assert config.llm == "smollm2-135m-instruct" and config.interface == "act" and config.latent_dim == 384
    total = sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
    assert total < 15_000_000
    with safe_open(str(d / "adapter" / "adapter_model.safetensors"), "pt") as f:
        keys = list(f.keys())
        shapes = {k: f.get_slice(k).get_shape() for k in keys}
    assert any("lora_A" in k for k in keys)
    assert not any("embed_tokens.weight" in k or "lm_head" in k for k in keys)
    assert [shapes[k] for k in keys if "trainable_tokens_delta" in k] == [[1, 576]]  # only the <ACT> row
    tokenizer = AutoTokenizer.from_pretrained(str(default_tokenizer_dir()))
    base_vocab = len(tokenizer)
    act_id, image_id = add_planner_tokens(tokenizer)
    with safe_open(str(d / "planner.safetensors"), "pt") as f:
        meta = f.metadata()
        assert {"vision.convs.0.weight", "projector.net.0.weight", "act_head.weight", "added_rows.embed"} <= set(f.keys())
    assert (int(meta["act_id"]), int(meta["image_id"]), int(meta["base_vocab"])) == (act_id, image_id, base_vocab)
    adapter = json.loads((d / "adapter" / "adapter_config.json").read_text())
    assert adapter["trainable_token_indices"] in ([act_id], {"embed_tokens": [act_id]})


def test_shipped_language_planner_is_the_text_baseline():
    from safetensors import safe_open

    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.inference import DEFAULT_PLANNER_DIR

    d = DEFAULT_PLANNER_DIR.parent / "language_planner"  # a sibling: its own method in lcb eval
    assert PlannerConfig.load(d / "config.json").interface == "language"
    with safe_open(str(d / "adapter" / "adapter_model.safetensors"), "pt") as f:
        assert not any("embed_tokens.weight" in k for k in f.keys())
