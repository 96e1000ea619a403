"""Conversations -> token ids, the same way for training and for inference.

The prompt is split into a system prefix (fixed per mode, so its KV cache is computed once) and the
rest; both sides tokenise the two parts separately, so the teacher-forced `<ACT>` state during
training is computed from exactly the ids that inference feeds. Image embeddings go at the start
of the last user turn (the current observation). Labels cover the final assistant turn only,
including its end-of-turn token so the model learns to stop.
"""
from __future__ import annotations

from dataclasses import dataclass

from .tokens import IMAGE_TOKEN

ROLES = ("user", "assistant")
IGNORE = -100


def validate_conversation(conversation, last_role: str) -> None:
    if not isinstance(conversation, (list, tuple)) or not conversation:
        raise ValueError(f"conversation must be a non-empty list of messages, got {conversation!r}")
    for i, message in enumerate(conversation):
        if not isinstance(message, dict) or set(message) != {"role", "content"}:
            raise ValueError(f"message {i} must be a dict with keys role and content, got {message!r}")
        if message["role"] not in ROLES:
            raise ValueError(f"message {i} role must be one of {ROLES}, got {message['role']!r}")
        content = message["content"]
        if not isinstance(content, str) or not content.strip():
            raise ValueError(f"message {i} content must be non-empty text, got {content!r}")
        if IMAGE_TOKEN in content:
            raise ValueError(f"message {i} must not contain {IMAGE_TOKEN} itself (the planner adds it): {content!r}")
    if conversation[-1]["role"] != last_role:
        raise ValueError(f"the last message must be from {last_role!r}, got {conversation[-1]['role']!r}")


def _with_image(conversation, image_placeholder: int | str) -> list[dict]:
    """image_placeholder: the number of bare `<image>` tokens, or the text with them
    (PlannerConfig.image_placeholder); it goes before the last user turn's text."""
    if isinstance(image_placeholder, int):
        image_placeholder = IMAGE_TOKEN * image_placeholder
    messages = [dict(m) for m in conversation]
    last_user = max(i for i, m in enumerate(messages) if m["role"] == "user")
    messages[last_user]["content"] = image_placeholder + "\n" + messages[last_user]["content"]
    return messages


def _render(tokenizer, messages, generation_prompt: bool) -> str:
    return tokenizer.apply_chat_template(messages, tokenize=False, add_generation_prompt=generation_prompt)


@dataclass
class PromptParts:
    prefix_text: str   # the system turn: identical for every request of a mode
    rest_text: str     # conversation (with image placeholders) + assistant header


def prompt_parts(tokenizer, system_prompt: str, conversation, image_placeholder: int | str) -> PromptParts:
    system = [{"role": "system", "content": system_prompt}]
    prefix = _render(tokenizer, system, False)
    full = _render(tokenizer, system + _with_image(conversation, image_placeholder), True)
    if not full.startswith(prefix):
        raise ValueError("the tokenizer's chat template does not render the system turn as a prefix; "
                         "prefix caching needs a prefix-consistent template")
    return PromptParts(prefix, full[len(prefix):])


def encode(tokenizer, text: str) -> list[int]:
    return tokenizer(text, add_special_tokens=False)["input_ids"]


class PromptTooLong(ValueError):
    """A conversation longer than max_prompt_tokens (a ValueError, with both numbers kept)."""

    def __init__(self, n_tokens: int, limit: int):
        super().__init__(f"conversation is too long: {n_tokens} tokens > max_prompt_tokens={limit}")
        self.n_tokens, self.limit = n_tokens, limit


def check_length(n_tokens: int, limit: int) -> None:
    if n_tokens > limit:
        raise PromptTooLong(n_tokens, limit)


@dataclass
class TrainingExample:
    input_ids: list[int]
    labels: list[int]         # IGNORE outside the final assistant turn
    prefix_len: int           # tokens of the system prefix


def training_example(tokenizer, system_prompt: str, conversation, image_placeholder: int | str,
                     max_tokens: int) -> TrainingExample:
    """Tokenise a conversation that ends with the assistant's reply to learn."""
    validate_conversation(conversation, last_role="assistant")
    parts = prompt_parts(tokenizer, system_prompt, conversation[:-1], image_placeholder)
    system = [{"role": "system", "content": system_prompt}]
    full = _render(tokenizer, system + _with_image(conversation, image_placeholder), False)
    if not full.startswith(parts.prefix_text + parts.rest_text):
        raise ValueError("the chat template is not prefix-consistent for assistant turns")
    prefix_ids = encode(tokenizer, parts.prefix_text)
    # The reply, as inference would see it: prompt ids, then the reply's own tokens. The template
    # may add a newline after the end-of-turn token; that is not part of what is generated.
    reply_text = full[len(parts.prefix_text) + len(parts.rest_text):]
    end = tokenizer.eos_token or ""
    if end and end in reply_text:
        reply_text = reply_text[: reply_text.index(end) + len(end)]
    prompt_ids = encode(tokenizer, parts.rest_text)
    reply_ids = encode(tokenizer, reply_text)
    input_ids = prefix_ids + prompt_ids + reply_ids
    check_length(len(input_ids), max_tokens)
    labels = [IGNORE] * (len(prefix_ids) + len(prompt_ids)) + reply_ids
    return TrainingExample(input_ids, labels, len(prefix_ids))


def pad_batch(examples: list[TrainingExample], pad_id: int) -> dict:
    """Right-pad to the longest example. The attention mask comes from the lengths, never from
    the pad id (pad = <|im_end|> also occurs inside every prompt)."""
    import torch

    length = max(len(e.input_ids) for e in examples)
    ids = torch.full((len(examples), length), pad_id, dtype=torch.long)      # (B, T)
    labels = torch.full((len(examples), length), IGNORE, dtype=torch.long)   # (B, T)
    mask = torch.zeros((len(examples), length), dtype=torch.long)            # (B, T)
    for i, e in enumerate(examples):
        n = len(e.input_ids)
        ids[i, :n] = torch.tensor(e.input_ids)
        labels[i, :n] = torch.tensor(e.labels)
        mask[i, :n] = 1
    return {"input_ids": ids, "attention_mask": mask, "labels": labels}
