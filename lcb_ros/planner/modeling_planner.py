"""LCBPlanner f_φ: LLM (+LoRA, trainable `<ACT>` row) + vision encoder/projector + z_ACT head.

z_ACT = Linear(last-layer hidden state at the `<ACT>` input position). The hidden state is the
final-norm output (the last entry of `hidden_states`), the same vector the LM head reads.

Checkpoint directory (no pickle):
  config.json               PlannerConfig
  planner.safetensors       vision.*, projector.*, act_head.*, added_rows.* (base rows of the
                            added tokens, so the adapter's `<ACT>` delta lands on the same values),
                            object_tokens.* (config.object_tokens: detector copy + embedding MLP)
  adapter/                  peft LoRA adapter saved without the embedding matrix (its trainable
                            token delta is only the `<ACT>` row)
"""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .adapter_widening import adapter_settings, needs_widening, widen_adapter
from .configuration_planner import PlannerConfig
from .prompting import IGNORE
from .tokens import add_planner_tokens
from .vision import Projector, VisionEncoder

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "planner.safetensors"
ADAPTER_DIR = "adapter"


def _base_model(llm):
    return llm.get_base_model() if hasattr(llm, "get_base_model") else llm


def _store_adapter_as(adapter_dir: Path, dtype: torch.dtype) -> None:
    """Rewrite peft's saved adapter weights in `dtype` (PlannerConfig.adapter_dtype), metadata kept."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    path = adapter_dir / "adapter_model.safetensors"
    with safe_open(str(path), "pt") as f:
        meta = f.metadata()
    tensors = load_file(str(path))
    save_file({k: v.to(dtype) if v.is_floating_point() else v for k, v in tensors.items()}, str(path), metadata=meta)


class LCBPlanner(nn.Module):
    def __init__(self, config: PlannerConfig, llm, tokenizer, act_id: int, image_id: int, base_vocab: int):
        super().__init__()
        self.config, self.llm, self.tokenizer = config, llm, tokenizer
        self.act_id, self.image_id, self.base_vocab = act_id, image_id, base_vocab
        hidden = _base_model(llm).config.hidden_size
        self.hidden_size = hidden
        self.vision = VisionEncoder(config.image_height, config.image_width, config.vision_channels, config.image_grid)
        self.projector = Projector(self.vision.out_dim, hidden)
        self.act_head = nn.Linear(hidden, config.latent_dim)
        self.object_tokens = None
        if config.object_tokens:
            from .object_tokens import ObjectTokens
            self.object_tokens = ObjectTokens(config.detector, hidden, config.object_token_form)
        # False until the detector holds trained weights (a checkpoint's, or a policy's via load_detector)
        self.detector_loaded = False

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def build(cls, config: PlannerConfig, dtype=torch.float32, lora: bool = True) -> "LCBPlanner":
        """Fresh planner around the base LLM named by `config.llm` (LoRA untrained)."""
        from .llm_loading import load_causal_lm

        llm, tokenizer = load_causal_lm(config.llm, dtype=dtype)
        base_vocab = llm.get_input_embeddings().weight.shape[0]
        act_id, image_id = add_planner_tokens(tokenizer)
        llm.resize_token_embeddings(len(tokenizer), mean_resizing=False)
        with torch.no_grad():  # deterministic init of the new rows: the mean embedding
            emb = llm.get_input_embeddings().weight
            emb[base_vocab:] = emb[:base_vocab].mean(0, keepdim=True)
            out = llm.get_output_embeddings()
            if out is not None and out.weight.data_ptr() != emb.data_ptr():
                out.weight[base_vocab:] = out.weight[:base_vocab].mean(0, keepdim=True)
        if lora:
            llm = cls._wrap_lora(llm, config, act_id)
        return cls(config, llm, tokenizer, act_id, image_id, base_vocab)

    @staticmethod
    def _lora_config(config: PlannerConfig, act_id: int):
        from peft import LoraConfig
        return LoraConfig(r=config.lora_r, lora_alpha=config.lora_alpha, lora_dropout=config.lora_dropout,
                          target_modules=list(config.lora_targets), trainable_token_indices=[act_id],
                          bias="none", task_type="CAUSAL_LM")

    @classmethod
    def _wrap_lora(cls, llm, config, act_id):
        from peft import get_peft_model
        return get_peft_model(llm, cls._lora_config(config, act_id))

    # ---- forward ------------------------------------------------------------------------------
    def image_embeddings(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] -> (B, N, hidden): the grid's, then the objects' (if any)."""
        grid = self.projector(self.vision(images))                   # (B, rows*cols, hidden)
        if self.object_tokens is None:
            return grid
        if not self.detector_loaded:
            raise ValueError("the planner's object-token detector has no weights: load a checkpoint that has "
                             "them, or call load_detector(policy, reference_latent)")
        return torch.cat([grid, self.object_tokens(images).to(grid.dtype)], 1)  # (B, N, hidden)

    def image_texts(self, images: torch.Tensor, partner_rng=None) -> list[str]:
        """The prompt text standing for each image (B, 3, H, W): config.image_placeholder, followed
        with config.scene_text by the detector's corner relations on that image (after the block set,
        with config.scene_blocks), then with config.scene_corners by which blocks lie in each
        corner. partner_rng: a random.Random that orders each clause's partners (training's
        ChatDataConfig.shuffle_partners); None = the fixed order."""
        if not self.config.scene_text:
            return [self.config.image_placeholder] * len(images)
        blocks = ""
        if self.config.scene_blocks:
            from sim_bridge.constants import BLOCKS_8

            blocks = f"\nBlocks: {', '.join(BLOCKS_8)}."
        xy = self.object_tokens.table_xy(images)                            # (B, S, 2), detected once
        texts = [f"{self.config.image_placeholder}{blocks}\nScene: {relations}." for relations in
                 self.object_tokens.corner_relations(xy, self.config.scene_text_form,
                                                     self.config.scene_partners, partner_rng,
                                                     self.config.partner_form)]
        if self.config.scene_corners:
            texts = [f"{text}\n{contents}." for text, contents in
                     zip(texts, self.object_tokens.corner_contents(xy, self.config.scene_corners_form))]
        return texts

    def load_detector(self, policy, reference_latent) -> None:
        """Give the object tokens a trained policy's block detector (a planner trained before them)."""
        if self.object_tokens is None:
            raise ValueError("this planner has object_tokens=False")
        self.object_tokens.load_detector(policy, reference_latent)
        self.detector_loaded = True

    def embed(self, input_ids: torch.Tensor, images: torch.Tensor | None) -> torch.Tensor:
        embeds = self.llm.get_input_embeddings()(input_ids)  # (B, T, hidden)
        is_image = input_ids == self.image_id                 # (B, T)
        n_slots = int(is_image.sum())
        if n_slots == 0:
            return embeds
        if images is None:
            raise ValueError(f"input has {n_slots} <image> placeholders but no images were given")
        feats = self.image_embeddings(images).to(embeds.dtype)  # (B, N, hidden)
        if n_slots != feats.shape[0] * feats.shape[1]:
            raise ValueError(f"{n_slots} <image> placeholders for {feats.shape[0]}x{feats.shape[1]} image embeddings")
        # masked scatter: placeholders are filled in row-major order, image b's N rows into sample b
        return embeds.masked_scatter(is_image.unsqueeze(-1), feats.reshape(-1, feats.shape[-1]))

    def z_from_hidden(self, hidden: torch.Tensor) -> torch.Tensor:
        z = self.act_head(hidden.float())  # (..., latent_dim)
        return F.normalize(z, dim=-1) if self.config.normalize_latent else z

    def forward(self, input_ids, attention_mask, images=None, labels=None, need_logits: bool = True) -> dict:
        """Teacher-forced pass. Returns logits, and for each sample the state at its last `<ACT>`
        input position: act_hidden (B, hidden), z_act (B, latent), has_act (B,). With labels also
        lm_loss and reply_exact (B,): whether the greedy prediction gets every labelled token right.
        need_logits=False skips the vocabulary projection (most of a small model's cost) except at
        the labelled positions, which is all the LM loss needs: "logits" is then the last position's."""
        embeds = self.embed(input_ids, images)
        out = self.llm(inputs_embeds=embeds, attention_mask=attention_mask, output_hidden_states=True,
                       use_cache=False, logits_to_keep=0 if need_logits else 1)
        last = out.hidden_states[-1]                                # (B, T, hidden), after final norm
        is_act = input_ids == self.act_id                           # (B, T)
        has_act = is_act.any(1)                                     # (B,)
        positions = torch.arange(input_ids.shape[1], device=input_ids.device)
        act_pos = torch.where(is_act, positions, -1).max(1).values.clamp(min=0)   # (B,)
        act_hidden = last[torch.arange(last.shape[0]), act_pos]     # (B, hidden)
        result = {"logits": out.logits, "act_hidden": act_hidden, "z_act": self.z_from_hidden(act_hidden),
                  "has_act": has_act}
        if labels is not None:
            # position t predicts token t + 1; a reply is a fifth of a training row, so projecting
            # only the labelled positions saves most of the (B, T, V) logits and their gradient
            target = labels[:, 1:]                                  # (B, T-1)
            labelled = target != IGNORE                             # (B, T-1)
            logits = (out.logits[:, :-1][labelled] if need_logits else
                      self.llm.get_output_embeddings()(last[:, :-1][labelled])).float()  # (N, V)
            result["lm_loss"] = F.cross_entropy(logits, target[labelled])
            with torch.no_grad():
                wrong = torch.zeros_like(labelled)
                wrong[labelled] = logits.argmax(-1) != target[labelled]
                result["reply_exact"] = ~wrong.any(1)               # (B,)
        return result

    def enable_activation_checkpointing(self) -> None:
        """Recompute each decoder layer's activations in the backward pass (training mode only): the
        same gradients for far less memory (TrainLCBConfig.activation_checkpointing). Non-reentrant,
        so the spliced image embeddings need no requires_grad trick."""
        base = _base_model(self.llm)
        if not getattr(base, "supports_gradient_checkpointing", False):
            raise ValueError(f"the LLM {type(base).__name__} ({self.config.llm!r}) does not support activation "
                             f"checkpointing")
        if hasattr(base, "activation_checkpointing_enable"):   # the name since transformers 5.x
            base.activation_checkpointing_enable(activation_checkpointing_kwargs={"use_reentrant": False})
        else:
            base.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})

    # ---- parameters ---------------------------------------------------------------------------
    def trainable_parameters(self):
        return [p for p in self.parameters() if p.requires_grad]

    def added_rows(self) -> dict:
        base = _base_model(self.llm)
        rows = {"added_rows.embed": self._base_embedding_weight(base)[self.base_vocab:].detach().clone()}
        out = base.get_output_embeddings()
        if out is not None and not self.tied:
            rows["added_rows.lm_head"] = out.weight[self.base_vocab:].detach().clone()
        return rows

    @property
    def tied(self) -> bool:
        return bool(getattr(_base_model(self.llm).config, "tie_word_embeddings", False))

    @staticmethod
    def _base_embedding_weight(base):
        layer = base.get_input_embeddings()
        layer = getattr(layer, "base_layer", layer)  # peft's trainable-tokens wrapper keeps the base layer
        return layer.weight

    # ---- save / load --------------------------------------------------------------------------
    def save_pretrained(self, directory) -> None:
        from safetensors.torch import save_file

        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        self.config.save(directory / CONFIG_NAME)
        tensors = {f"vision.{k}": v for k, v in self.vision.state_dict().items()}
        tensors.update({f"projector.{k}": v for k, v in self.projector.state_dict().items()})
        tensors.update({f"act_head.{k}": v for k, v in self.act_head.state_dict().items()})
        if self.object_tokens is not None:
            if not self.detector_loaded:
                raise ValueError("refusing to save a planner whose object-token detector has no weights")
            tensors.update({f"object_tokens.{k}": v for k, v in self.object_tokens.state_dict().items()})
        tensors.update(self.added_rows())
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(directory / WEIGHTS_NAME),
                  metadata={"act_id": str(self.act_id), "image_id": str(self.image_id),
                            "base_vocab": str(self.base_vocab)})
        self.llm.save_pretrained(str(directory / ADAPTER_DIR), save_embedding_layers=False)
        if self.config.adapter_dtype != "float32":
            _store_adapter_as(directory / ADAPTER_DIR, getattr(torch, self.config.adapter_dtype))

    @classmethod
    def from_pretrained(cls, directory, dtype=torch.float32, config_overrides: dict | None = None) -> "LCBPlanner":
        from peft import PeftModel
        from safetensors import safe_open
        from safetensors.torch import load_file

        directory = Path(directory)
        if not (directory / CONFIG_NAME).is_file():
            raise FileNotFoundError(f"no planner checkpoint at {directory} (missing {CONFIG_NAME})")
        data = PlannerConfig.load(directory / CONFIG_NAME).to_dict()
        saved_object_tokens = data["object_tokens"]
        data.update(config_overrides or {})
        config = PlannerConfig.from_dict(data)
        model = cls.build(config, dtype=dtype, lora=False)
        tensors = load_file(str(directory / WEIGHTS_NAME))
        with safe_open(str(directory / WEIGHTS_NAME), "pt") as f:
            meta = f.metadata() or {}
        if not {"act_id", "base_vocab"} <= set(meta):
            raise ValueError(f"{directory / WEIGHTS_NAME} has no act_id/base_vocab metadata (metadata: {meta!r}); "
                             f"write planner checkpoints with LCBPlanner.save_pretrained")
        if int(meta["act_id"]) != model.act_id or int(meta["base_vocab"]) != model.base_vocab:
            raise ValueError(f"checkpoint {directory} was made for a tokenizer with act_id={meta['act_id']} "
                             f"base_vocab={meta['base_vocab']}; the base LLM {config.llm!r} gives "
                             f"act_id={model.act_id} base_vocab={model.base_vocab}")
        with torch.no_grad():
            emb = model.llm.get_input_embeddings().weight
            emb[model.base_vocab:] = tensors["added_rows.embed"].to(emb.dtype)
            if "added_rows.lm_head" in tensors:
                out = model.llm.get_output_embeddings().weight
                out[model.base_vocab:] = tensors["added_rows.lm_head"].to(out.dtype)
        saved_adapter = adapter_settings(directory / ADAPTER_DIR)
        if needs_widening(saved_adapter, config):  # more rank or modules than saved: see adapter_widening
            model.llm = cls._wrap_lora(model.llm, config, model.act_id)
            widen_adapter(model.llm, directory / ADAPTER_DIR, saved_adapter, config.lora_r, config.lora_alpha)
        else:
            model.llm = PeftModel.from_pretrained(model.llm, str(directory / ADAPTER_DIR), is_trainable=True)
        for name, module in (("vision", model.vision), ("projector", model.projector), ("act_head", model.act_head)):
            module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
        objects = {k[len("object_tokens."):]: v for k, v in tensors.items() if k.startswith("object_tokens.")}
        if model.object_tokens is not None and objects:
            model.object_tokens.load_state_dict(objects)
            model.detector_loaded = True
        elif model.object_tokens is not None and saved_object_tokens:
            raise ValueError(f"{directory / WEIGHTS_NAME} has no object_tokens.* weights, but its config has object_tokens")
        return model

    def merged_llm(self):
        """The LLM with LoRA and the `<ACT>` delta merged into the weights (fast decoding)."""
        if hasattr(self.llm, "merge_and_unload"):
            self.llm = self.llm.merge_and_unload()
        return self.llm
