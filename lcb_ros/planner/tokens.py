"""The planner's two added special tokens.

`<ACT>` is added with lstrip=True: as a plain special token, "cube <ACT>" tokenises with a stray
space token before it, which would make the training targets differ from what greedy decoding
produces. `<image>` marks where projected image embeddings are spliced into the input; its own
embedding row is never read.
"""
from __future__ import annotations

ACT_TOKEN = "<ACT>"
IMAGE_TOKEN = "<image>"


def add_planner_tokens(tokenizer) -> tuple[int, int]:
    """Add `<ACT>` and `<image>` to `tokenizer` (idempotent); return (act_id, image_id)."""
    from tokenizers import AddedToken

    have = set(tokenizer.get_vocab())
    new = []
    if ACT_TOKEN not in have:
        new.append(AddedToken(ACT_TOKEN, lstrip=True, rstrip=False, special=True, normalized=False))
    if IMAGE_TOKEN not in have:
        new.append(AddedToken(IMAGE_TOKEN, lstrip=False, rstrip=False, special=True, normalized=False))
    if new:
        tokenizer.add_special_tokens({"additional_special_tokens": new}, replace_extra_special_tokens=False)
    act_id = tokenizer.convert_tokens_to_ids(ACT_TOKEN)
    image_id = tokenizer.convert_tokens_to_ids(IMAGE_TOKEN)
    return int(act_id), int(image_id)
