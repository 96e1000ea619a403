"""Shared helpers for the planner tests: a tiny Llama with the real SmolLM2 tokenizer, saved as a
local HF directory (so the planner loads it exactly like any other local LLM)."""
from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def make_tiny_llm_dir(path) -> str:
    import torch
    from transformers import AutoTokenizer, LlamaConfig, LlamaForCausalLM

    from lcb_ros.planner.llm_loading import default_tokenizer_dir

    tokenizer = AutoTokenizer.from_pretrained(str(default_tokenizer_dir()))
    config = LlamaConfig(vocab_size=len(tokenizer), hidden_size=64, intermediate_size=128, num_hidden_layers=2,
                         num_attention_heads=4, num_key_value_heads=2, max_position_embeddings=1024,
                         tie_word_embeddings=True, bos_token_id=1, eos_token_id=2, pad_token_id=2)
    torch.manual_seed(0)
    LlamaForCausalLM(config).save_pretrained(str(path))
    tokenizer.save_pretrained(str(path))
    return str(path)


def tiny_planner_config(llm_dir: str, **overrides):
    from lcb_ros.planner import PlannerConfig

    fields = dict(llm=llm_dir, latent_dim=16, image_width=32, image_height=18, vision_channels=(8, 8),
                  image_grid=(1, 2), max_new_tokens=12, lora_r=4, lora_alpha=8)
    fields.update(overrides)
    return PlannerConfig(**fields)
