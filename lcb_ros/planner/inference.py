"""Planner: the inference side of f_φ. `plan(image, conversation, mode)` -> PlanResult.

Modes:
  full   greedy decoding of the reply on the KV cache until `<ACT>` is produced, then one forward of
         `<ACT>` whose last-layer state gives z_ACT; a reply without `<ACT>` is a chat answer (no latent).
  short  the short reply (`config.short_draft`, "Sure, <ACT>.") is appended to the prompt and verified
         in the same forward (speculative draft): if greedy decoding would have produced every draft
         token up to `<ACT>`, z_ACT comes from that forward with no decoding at all; otherwise the
         cache is cut back to the accepted tokens and decoding goes on as in full mode. The result
         is exactly what greedy decoding gives, only cheaper.
The system turn of each mode is prefilled once and its KV cache reused (cut back after each call).
LoRA and the `<ACT>` delta are merged into the weights first: the unmerged wrapper decodes ≈2.7×
slower. `plan` holds a lock, so the ROS node may call it from its own thread.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lcb_ros.image_ops import resize_rgb

from .configuration_planner import MODES
from .modeling_planner import LCBPlanner
from .prompting import check_length, encode, prompt_parts, validate_conversation
from .tokens import ACT_TOKEN

DEFAULT_PLANNER_DIR = Path(__file__).resolve().parent.parent / "checkpoints" / "default" / "planner"
ASPECT_TOLERANCE = 0.02


@dataclass
class PlanResult:
    text: str
    z_act: np.ndarray | None         # (latent_dim,) float32, None when the reply is not actionable
    timings: dict = field(default_factory=dict)   # prefill_ms, decode_ms, total_ms, decoded_tokens, ...
    reply_ids: list = field(default_factory=list)  # the reply's token ids (up to and including <ACT>)
    # (hidden,) float32 last-layer state at <ACT> that z_act was read from (None without <ACT>):
    # what `lcb train act-head --rows-from episodes` fits the head on
    act_hidden: np.ndarray | None = None


def image_to_tensor(image: np.ndarray, width: int, height: int) -> torch.Tensor:
    """(H, W, 3) uint8 camera frame -> (1, 3, height, width) float in [0, 1]; area-resized."""
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        shape = getattr(image, "shape", None)
        raise ValueError(f"image must be an (H, W, 3) uint8 array, got shape {shape} dtype {getattr(image, 'dtype', type(image))}")
    h, w = image.shape[:2]
    if abs((w / h) / (width / height) - 1.0) > ASPECT_TOLERANCE:
        raise ValueError(f"image size {w}x{h} does not have the planner's aspect ratio {width}x{height}")
    rgb = resize_rgb(image, width, height)
    return torch.from_numpy(np.array(rgb)).permute(2, 0, 1).unsqueeze(0).float() / 255.0


class Planner:
    def __init__(self, model: LCBPlanner):
        self.config = model.config
        self.model = model.eval()
        self.tokenizer = model.tokenizer
        self.llm = model.merged_llm().eval()
        self.dtype = torch.bfloat16 if self.config.inference_dtype == "bfloat16" else torch.float32
        self.llm.to(self.dtype)
        self.act_id = model.act_id
        self.eos_id = self.tokenizer.eos_token_id
        self._prefix = {}          # mode -> (prefix ids, DynamicCache of the system turn)
        self._lock = threading.Lock()

    @classmethod
    def from_pretrained(cls, directory=None, **config_overrides) -> "Planner":
        directory = Path(directory) if directory else DEFAULT_PLANNER_DIR
        return cls(LCBPlanner.from_pretrained(directory, config_overrides=config_overrides or None))

    @property
    def latent_dim(self) -> int:
        return self.config.latent_dim

    # ---- model calls --------------------------------------------------------------------------
    def _forward(self, embeds, cache):
        past = cache.get_seq_length()
        n = embeds.shape[1]
        mask = torch.ones(1, past + n, dtype=torch.long)     # always explicit: pad id = <|im_end|>
        positions = torch.arange(past, past + n).unsqueeze(0)
        out = self.llm(inputs_embeds=embeds, attention_mask=mask, position_ids=positions, cache=cache,
                       use_cache=True, output_hidden_states=True)
        return out.logits[0].float(), out.hidden_states[-1][0]   # (n, V), (n, hidden)

    def _embed_ids(self, ids: list[int], image: torch.Tensor | None):
        input_ids = torch.tensor([ids])
        return self.model.embed(input_ids, image).to(self.dtype)     # (1, n, hidden)

    def _prefix_cache(self, mode: str):
        if mode not in self._prefix:
            from transformers import DynamicCache
            ids = encode(self.tokenizer, prompt_parts(self.tokenizer, self.config.system_prompt(mode),
                                                      [{"role": "user", "content": "x"}], 0).prefix_text)
            cache = DynamicCache()
            self._forward(self._embed_ids(ids, None), cache)
            self._prefix[mode] = (ids, cache)
        return self._prefix[mode]

    def _draft_ids(self) -> list[int]:
        """Draft tokens up to and including `<ACT>`, tokenised on their own like training replies
        (`prompting.training_example`), so an accepted draft has exactly the trained ids."""
        draft = self.config.short_draft
        return encode(self.tokenizer, draft[: draft.index(ACT_TOKEN) + len(ACT_TOKEN)])

    # ---- the API ------------------------------------------------------------------------------
    @torch.inference_mode()
    def plan(self, image: np.ndarray, conversation, mode: str = "short") -> PlanResult:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        validate_conversation(conversation, last_role="user")
        pixels = image_to_tensor(image, self.config.image_width, self.config.image_height)
        with self._lock:
            t0 = time.perf_counter()
            prefix_ids, cache = self._prefix_cache(mode)
            try:
                return self._plan_locked(pixels, conversation, mode, prefix_ids, cache, t0)
            finally:
                extra = cache.get_seq_length() - len(prefix_ids)
                if extra > 0:
                    cache.crop(-extra)

    def _plan_locked(self, pixels, conversation, mode, prefix_ids, cache, t0) -> PlanResult:
        parts = prompt_parts(self.tokenizer, self.config.system_prompt(mode), conversation,
                             self.model.image_texts(pixels)[0])
        rest_ids = encode(self.tokenizer, parts.rest_text)
        check_length(len(prefix_ids) + len(rest_ids), self.config.max_prompt_tokens)
        # the language baseline has no short form: its reply is the instruction itself
        draft = self._draft_ids() if mode == "short" and self.config.interface == "act" else []
        logits, hidden = self._forward(self._embed_ids(rest_ids + draft, pixels), cache)
        t_prefill = time.perf_counter()
        n_rest = len(rest_ids)
        # logits[n_rest - 1 + k] predicts draft[k]; accept the longest prefix greedy agrees with
        predicted = logits[n_rest - 1:].argmax(-1).tolist()
        accepted = 0
        while accepted < len(draft) and predicted[accepted] == draft[accepted]:
            accepted += 1
        timings = {"prompt_tokens": len(prefix_ids) + n_rest, "draft_accepted": accepted, "draft_len": len(draft)}
        if draft and accepted == len(draft):   # the whole short reply verified: its last token is <ACT>
            state = hidden[n_rest + accepted - 1].unsqueeze(0)
            z = self.model.z_from_hidden(state)[0]
            timings.update(prefill_ms=1e3 * (t_prefill - t0), decode_ms=0.0, decoded_tokens=0,
                           total_ms=1e3 * (time.perf_counter() - t0))
            return PlanResult(self.config.short_draft, z.float().numpy().copy(), timings, list(draft),
                              state[0].float().numpy().copy())
        if len(draft) > accepted:
            cache.crop(-(len(draft) - accepted))
        reply = draft[:accepted]
        next_id = predicted[accepted]
        z = state = None
        while len(reply) < self.config.max_new_tokens and next_id != self.eos_id:
            reply.append(next_id)
            logits, hidden = self._forward(self._embed_ids([next_id], None), cache)
            if next_id == self.act_id:   # the forward of <ACT> itself: its state is the latent
                state = hidden[-1:].float()
                z = self.model.z_from_hidden(state)[0]
                break
            next_id = int(logits[-1].argmax())
        t_end = time.perf_counter()
        timings.update(prefill_ms=1e3 * (t_prefill - t0), decode_ms=1e3 * (t_end - t_prefill),
                       decoded_tokens=len(reply) - accepted, total_ms=1e3 * (t_end - t0))
        text = self.tokenizer.decode(reply, skip_special_tokens=False).strip()
        return PlanResult(text, None if z is None else z.float().numpy().copy(), timings, reply,
                          None if state is None else state[0].numpy().copy())
