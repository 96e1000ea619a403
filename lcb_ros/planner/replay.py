"""Replay answers: the base LLM's own greedy replies to general prompts, per inference mode.

Fine-tuning on action templates alone made the model answer general questions with "Sure, I will
…" (platform_notes.md); training on these answers as well keeps its chat behaviour. They are made
once per (base LLM, prompts, system prompt) and cached as JSON under the lcb_ros cache.
"""
from __future__ import annotations

import hashlib
import json
import re

from .llm_loading import cache_root


def _trim(text: str, finished: bool) -> str:
    """An answer cut by the token budget is trimmed to its last full sentence (so the model is not
    taught to stop mid-sentence)."""
    text = text.strip()
    if finished:
        return text
    ends = [m.end() for m in re.finditer(r"[.!?](\s|$)", text)]
    return text[: ends[-1]].strip() if ends else text


def generate_answers(llm, tokenizer, prompts: list[str], system_prompt: str, max_new_tokens: int = 64,
                     batch_size: int = 8, suppress_ids: tuple = ()) -> list[str]:
    """Greedy base-model answers, batched with left padding and an explicit attention mask.
    `suppress_ids`: tokens the base model never had (<ACT>, <image>), kept out of its answers."""
    import torch

    side = tokenizer.padding_side
    tokenizer.padding_side = "left"
    answers = []
    try:
        for start in range(0, len(prompts), batch_size):
            chunk = prompts[start:start + batch_size]
            texts = [tokenizer.apply_chat_template([{"role": "system", "content": system_prompt},
                                                    {"role": "user", "content": p}],
                                                   tokenize=False, add_generation_prompt=True) for p in chunk]
            enc = tokenizer(texts, return_tensors="pt", padding=True, add_special_tokens=False)
            with torch.inference_mode():
                out = llm.generate(**enc, max_new_tokens=max_new_tokens, do_sample=False,
                                   pad_token_id=tokenizer.pad_token_id, eos_token_id=tokenizer.eos_token_id,
                                   suppress_tokens=list(suppress_ids) or None)
            for row in out[:, enc["input_ids"].shape[1]:]:
                ids = row.tolist()
                finished = tokenizer.eos_token_id in ids
                if finished:
                    ids = ids[: ids.index(tokenizer.eos_token_id)]
                answers.append(_trim(tokenizer.decode(ids, skip_special_tokens=True), finished))
    finally:
        tokenizer.padding_side = side
    return answers


def cached_answers(llm_name: str, llm, tokenizer, prompts: list[str], system_prompt: str,
                   max_new_tokens: int = 64, suppress_ids: tuple = ()) -> dict[str, str]:
    """{prompt: answer}, generated on first use and cached by content hash."""
    key = hashlib.sha256(json.dumps([llm_name, prompts, system_prompt, max_new_tokens]).encode()).hexdigest()[:16]
    path = cache_root() / "replay" / f"{key}.json"
    if path.is_file():
        return json.loads(path.read_text())["answers"]
    answers = dict(zip(prompts, generate_answers(llm, tokenizer, prompts, system_prompt, max_new_tokens,
                                                       suppress_ids=suppress_ids)))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps({"llm": llm_name, "system_prompt": system_prompt, "answers": answers}, indent=1))
    tmp.rename(path)
    return answers
