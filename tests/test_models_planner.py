"""LCB planner on a tiny Llama with the real SmolLM2 tokenizer: <ACT> handling, LoRA row
isolation, teacher-forced vs inference latent, save/load, bad inputs."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest_planner import make_tiny_llm_dir, tiny_planner_config

ACTIONABLE = [{"role": "user", "content": "Can you push the red moon to the blue cube?"}]
REPLY = "Sure, I will push the red moon to the blue cube <ACT>."


@pytest.fixture(scope="module")
def llm_dir(tmp_path_factory):
    return make_tiny_llm_dir(tmp_path_factory.mktemp("tiny_llm"))


def _batch(planner, conversations, mode="full"):
    from lcb_ros.planner.prompting import pad_batch, training_example

    cfg = planner.config
    examples = [training_example(planner.tokenizer, cfg.system_prompt(mode), c, cfg.num_image_tokens,
                                 cfg.max_prompt_tokens) for c in conversations]
    return pad_batch(examples, planner.tokenizer.pad_token_id)


@pytest.fixture(scope="module")
def trained(llm_dir):
    """A tiny planner after a few optimiser steps on one actionable reply, plus its pre-training
    embedding matrix."""
    from lcb_ros.planner.modeling_planner import LCBPlanner

    torch.manual_seed(0)
    planner = LCBPlanner.build(tiny_planner_config(llm_dir))
    before = planner.llm.get_input_embeddings().weight.detach().clone()
    batch = _batch(planner, [ACTIONABLE + [{"role": "assistant", "content": REPLY}]])
    images = torch.rand(1, 3, 18, 32)
    opt = torch.optim.AdamW(planner.trainable_parameters(), lr=1e-2)
    for _ in range(40):
        loss = planner(batch["input_ids"], batch["attention_mask"], images, batch["labels"])["lm_loss"]
        loss.backward()
        opt.step()
        opt.zero_grad()
    return planner, before, images


def _uint8(images):
    return np.ascontiguousarray((images[0].permute(1, 2, 0) * 255).round().numpy().astype(np.uint8))


def test_act_token_is_one_token_without_stray_space(llm_dir):
    from transformers import AutoTokenizer

    from lcb_ros.planner.tokens import add_planner_tokens

    tok = AutoTokenizer.from_pretrained(llm_dir)
    act_id, image_id = add_planner_tokens(tok)
    ids = tok("the blue cube <ACT>.", add_special_tokens=False)["input_ids"]
    assert ids[-2] == act_id and tok.convert_ids_to_tokens(ids[-3]) == "Ġcube"
    assert add_planner_tokens(tok) == (act_id, image_id)  # idempotent


def test_only_the_act_row_changes_among_embedding_rows(trained):
    planner, before, _ = trained
    # the trainable-tokens wrapper keeps the base rows and a delta for <ACT>: compare effective rows
    emb = planner.llm.get_input_embeddings()
    ids = torch.arange(before.shape[0])
    after = emb(ids).detach()
    changed = (after != before).any(1).nonzero().flatten().tolist()
    assert changed == [planner.act_id]


def test_lora_and_vision_parameters_train(trained, llm_dir):
    from lcb_ros.planner.modeling_planner import LCBPlanner

    planner, _, _ = trained
    torch.manual_seed(0)
    fresh = LCBPlanner.build(tiny_planner_config(llm_dir))
    names = [n for n, p in planner.named_parameters() if p.requires_grad]
    assert any("lora_B" in n for n in names) and any(n.startswith("vision.") for n in names)
    assert not any("embed_tokens.base_layer" in n or n.endswith("embed_tokens.weight") for n in names)
    fresh_params = dict(fresh.named_parameters())
    lora_b = [n for n in names if "lora_B" in n][0]
    assert not torch.equal(dict(planner.named_parameters())[lora_b], fresh_params[lora_b])


def test_the_lm_loss_on_labelled_positions_equals_the_loss_over_full_logits(trained):
    """Training projects only the reply's positions onto the vocabulary; the loss, its gradient and
    the exact-reply flags must be those of the full (B, T, V) logits."""
    import torch.nn.functional as F

    from lcb_ros.planner.prompting import IGNORE

    planner, _, images = trained
    general = [{"role": "user", "content": "What is a robot?"}, {"role": "assistant", "content": "A machine."}]
    batch = _batch(planner, [ACTIONABLE + [{"role": "assistant", "content": REPLY}], general])
    pixels = images.expand(2, -1, -1, -1)
    sparse = planner(batch["input_ids"], batch["attention_mask"], pixels, batch["labels"], need_logits=False)
    full = planner(batch["input_ids"], batch["attention_mask"], pixels, batch["labels"], need_logits=True)
    logits, target = full["logits"][:, :-1].float(), batch["labels"][:, 1:]          # (B, T-1, V), (B, T-1)
    reference = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), target.reshape(-1), ignore_index=IGNORE)
    torch.testing.assert_close(sparse["lm_loss"], reference)
    exact = ((logits.argmax(-1) == target) | (target == IGNORE)).all(1)             # (B,)
    assert torch.equal(sparse["reply_exact"], exact)
    relabelled = batch["labels"].clone()                   # row 0's labels := its own greedy prediction
    relabelled[0, 1:] = torch.where(target[0] == IGNORE, IGNORE, logits[0].argmax(-1))
    flags = planner(batch["input_ids"], batch["attention_mask"], pixels, relabelled, need_logits=False)["reply_exact"]
    assert flags.tolist() == [True, bool(exact[1])]
    assert sparse["logits"].shape[1] == 1                                           # the full projection was skipped

    def grads(loss):
        planner.zero_grad(set_to_none=True)
        loss.backward()
        return [p.grad.clone() for p in planner.trainable_parameters() if p.grad is not None]

    a, b = grads(sparse["lm_loss"]), grads(reference)
    assert len(a) == len(b) > 0
    for ga, gb in zip(a, b):
        torch.testing.assert_close(ga, gb)
    planner.zero_grad(set_to_none=True)


def test_teacher_forced_act_state_equals_inference_state(trained):
    from lcb_ros.planner.inference import Planner
    from lcb_ros.planner.prompting import encode, prompt_parts

    planner, _, images = trained
    # teacher-forced on the ids the planner itself will decode
    runtime = Planner(_copy(planner))
    result = runtime.plan(_uint8(images), ACTIONABLE, mode="full")
    assert result.reply_ids and result.reply_ids[-1] == planner.act_id, result.text
    assert result.z_act is not None and result.z_act.shape == (16,)
    with torch.no_grad():   # z_act is the head's reading of the state it reports
        z_from_state = planner.z_from_hidden(torch.from_numpy(result.act_hidden)[None])[0].numpy()
    np.testing.assert_allclose(result.z_act, z_from_state, rtol=1e-5, atol=1e-6)
    cfg = planner.config
    parts = prompt_parts(planner.tokenizer, cfg.full_system_prompt, ACTIONABLE, cfg.num_image_tokens)
    ids = encode(planner.tokenizer, parts.prefix_text) + encode(planner.tokenizer, parts.rest_text) + result.reply_ids
    input_ids = torch.tensor([ids])
    pixels = torch.from_numpy(_uint8(images)).permute(2, 0, 1).unsqueeze(0).float() / 255.0
    with torch.no_grad():
        z_tf = planner(input_ids, torch.ones_like(input_ids), pixels)["z_act"][0].numpy()
    np.testing.assert_allclose(result.z_act, z_tf, rtol=1e-4, atol=1e-5)


def test_short_mode_accepted_draft_gives_the_decoded_latent(trained):
    """When the short draft is exactly what greedy decoding produces, the one-forward latent
    equals the decoded one, and no token is decoded."""
    from lcb_ros.planner.inference import Planner

    planner, _, images = trained
    decoded = Planner(_copy(planner)).plan(_uint8(images), ACTIONABLE, mode="short")
    assert decoded.z_act is not None
    draft_text = planner.tokenizer.decode(decoded.reply_ids)
    fast = Planner(_copy(planner, short_draft=draft_text)).plan(_uint8(images), ACTIONABLE, mode="short")
    assert fast.timings["draft_accepted"] == fast.timings["draft_len"] > 0
    assert fast.timings["decoded_tokens"] == 0
    np.testing.assert_allclose(fast.z_act, decoded.z_act, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(fast.act_hidden, decoded.act_hidden, rtol=1e-4, atol=1e-5)


def test_plan_repeats_identically_and_accepts_camera_size(trained):
    from lcb_ros.planner.inference import Planner

    planner, _, images = trained
    runtime = Planner(_copy(planner))
    small = _uint8(images)
    camera = np.repeat(np.repeat(small, 10, axis=0), 10, axis=1)    # (180, 320, 3): box resize is exact
    a = runtime.plan(small, ACTIONABLE, mode="full")
    b = runtime.plan(camera, ACTIONABLE, mode="full")   # the prefix cache must have been cut back
    assert a.text == b.text
    np.testing.assert_allclose(a.z_act, b.z_act, rtol=1e-5, atol=1e-6)


def test_save_load_is_bit_exact(trained, tmp_path):
    from lcb_ros.planner.modeling_planner import LCBPlanner

    planner, _, images = trained
    planner.save_pretrained(tmp_path / "ckpt")
    loaded = LCBPlanner.from_pretrained(tmp_path / "ckpt")
    batch = _batch(planner, [ACTIONABLE + [{"role": "assistant", "content": REPLY}]])
    with torch.no_grad():
        a = planner(batch["input_ids"], batch["attention_mask"], images)
        b = loaded(batch["input_ids"], batch["attention_mask"], images)
    assert torch.equal(a["logits"], b["logits"]) and torch.equal(a["z_act"], b["z_act"])
    adapter = sum(f.stat().st_size for f in (tmp_path / "ckpt" / "adapter").iterdir())
    assert adapter < 200_000  # no embedding matrix in the adapter


def test_a_float16_adapter_halves_the_file_and_loads_to_its_rounded_weights(trained, tmp_path):
    """adapter_dtype="float16": the adapter file stores each LoRA weight once rounded to float16,
    at half the bytes; loading gives those values in float32, and a load saved again is the same file."""
    from safetensors.torch import load_file

    from lcb_ros.planner.modeling_planner import LCBPlanner

    planner, _, images = trained
    planner.save_pretrained(tmp_path / "full")
    _copy(planner, adapter_dtype="float16").save_pretrained(tmp_path / "half")
    full = load_file(tmp_path / "full" / "adapter" / "adapter_model.safetensors")
    half = load_file(tmp_path / "half" / "adapter" / "adapter_model.safetensors")
    assert set(full) == set(half) and {v.dtype for v in half.values()} == {torch.float16}
    sizes = [(tmp_path / d / "adapter" / "adapter_model.safetensors").stat().st_size for d in ("full", "half")]
    assert sizes[1] < 0.6 * sizes[0]
    loaded = LCBPlanner.from_pretrained(tmp_path / "half")
    assert loaded.config.adapter_dtype == "float16"
    from peft import get_peft_model_state_dict

    state = get_peft_model_state_dict(loaded.llm, save_embedding_layers=False)
    assert set(state) == set(half) and any("lora_A" in k for k in state)
    for key, value in half.items():
        assert state[key].dtype == torch.float32 and torch.equal(state[key], value.float())
    loaded.save_pretrained(tmp_path / "again")
    assert (tmp_path / "again" / "adapter" / "adapter_model.safetensors").read_bytes() == \
        (tmp_path / "half" / "adapter" / "adapter_model.safetensors").read_bytes()
    batch = _batch(planner, [ACTIONABLE + [{"role": "assistant", "content": REPLY}]])
    with torch.no_grad():
        a = loaded(batch["input_ids"], batch["attention_mask"], images)["z_act"]
        b = planner(batch["input_ids"], batch["attention_mask"], images)["z_act"]
    assert torch.allclose(a, b, atol=1e-2)       # the rounding moves z_ACT a little, not far
    from lcb_ros.planner import PlannerConfig
    with pytest.raises(ValueError, match="adapter_dtype.*'bfloat8'"):
        PlannerConfig(adapter_dtype="bfloat8")


def test_weights_rewritten_without_the_token_metadata_are_refused_by_name(trained, tmp_path):
    from safetensors.torch import load_file, save_file

    from lcb_ros.planner.modeling_planner import LCBPlanner

    planner, _, _ = trained
    planner.save_pretrained(tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / "planner.safetensors"
    save_file(load_file(weights), weights)   # e.g. a hand-edited head, saved without metadata=
    with pytest.raises(ValueError, match=r"planner.safetensors has no act_id/base_vocab metadata"):
        LCBPlanner.from_pretrained(tmp_path / "ckpt")


def test_bad_inputs_name_the_value(trained):
    from lcb_ros.planner import PlannerConfig
    from lcb_ros.planner.inference import Planner

    planner, _, images = trained
    runtime = Planner(_copy(planner, max_prompt_tokens=80))
    good = _uint8(images)
    with pytest.raises(ValueError, match=r"200x100"):
        runtime.plan(np.zeros((100, 200, 3), np.uint8), ACTIONABLE)
    with pytest.raises(ValueError, match=r"\(18, 32\)"):
        runtime.plan(good[..., 0], ACTIONABLE)
    with pytest.raises(ValueError, match=r"content must be non-empty.*''"):
        runtime.plan(good, [{"role": "user", "content": ""}])
    long = [{"role": "user", "content": "push the red moon " * 40}]
    with pytest.raises(ValueError, match=r"too long: \d+ tokens > max_prompt_tokens=80"):
        runtime.plan(good, long)
    with pytest.raises(ValueError, match=r"'medium'"):
        runtime.plan(good, ACTIONABLE, mode="medium")
    with pytest.raises(ValueError, match=r"-3"):
        PlannerConfig(latent_dim=-3)


def _copy(planner, **overrides):
    """An independent LCBPlanner with the same weights (Planner merges LoRA in place)."""
    import copy

    clone = copy.deepcopy(planner)
    if overrides:
        from lcb_ros.planner import PlannerConfig
        clone.config = PlannerConfig.from_dict({**clone.config.to_dict(), **overrides})
    return clone


def test_activation_checkpointing_keeps_the_gradients_and_fewer_activations(llm_dir):
    """TrainLCBConfig.activation_checkpointing: the same loss and gradients, with the decoder layers'
    activations recomputed in the backward pass instead of kept from the forward."""
    from lcb_ros.planner.modeling_planner import LCBPlanner

    torch.manual_seed(0)
    planner = LCBPlanner.build(tiny_planner_config(llm_dir)).train()
    batch = _batch(planner, [ACTIONABLE + [{"role": "assistant", "content": REPLY}]])
    images = torch.rand(1, 3, 18, 32)
    weights = {p.data_ptr() for p in planner.parameters()}

    def step():
        kept = []   # tensors autograd keeps for the backward pass that are not weights
        planner.zero_grad(set_to_none=True)
        with torch.autograd.graph.saved_tensors_hooks(
                lambda t: (kept.append(t.data_ptr() not in weights), t)[1], lambda t: t):
            out = planner(batch["input_ids"], batch["attention_mask"], images, batch["labels"], need_logits=False)
        (out["lm_loss"] + out["z_act"].square().sum()).backward()
        return out["lm_loss"].detach(), [p.grad.clone() for p in planner.trainable_parameters()], sum(kept)

    loss, grads, kept = step()
    planner.enable_activation_checkpointing()
    loss_ckpt, grads_ckpt, kept_ckpt = step()
    torch.testing.assert_close(loss_ckpt, loss)
    for g, g_ckpt in zip(grads, grads_ckpt):
        torch.testing.assert_close(g_ckpt, g)
    assert kept_ckpt < kept / 2, (kept_ckpt, kept)
