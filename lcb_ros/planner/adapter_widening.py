"""Start a larger LoRA adapter from a saved smaller one, without changing what the model computes.

`lcb train lcb --init DIR --planner '{"lora_r": 16, "lora_targets": [...]}'` asks for more adapter
capacity than DIR was trained with. Loading DIR's adapter as saved would quietly keep its rank and
modules while the config claimed the new ones. Instead the new adapter is built and the saved one is
written into it so that the output is the same at step 0:

- a module both adapters wrap: the saved lora_A rows go into the first rows of the new A, the saved
  lora_B columns into the first columns of the new B, rescaled by (old alpha / old r) / (new alpha /
  new r) so the product B·A·scale is unchanged. The new A rows keep peft's random init and the new B
  columns are zero, so the extra rank adds nothing until it trains (and it can train: B's gradient
  goes through the random A rows);
- a module only the new adapter wraps: peft's own init (B = 0), an identity until it trains;
- the `<ACT>` token delta is copied as it is.

Dropping a saved module or lowering the rank would lose what was trained, so those are errors.
"""
from __future__ import annotations

import json
from pathlib import Path


def adapter_settings(adapter_dir: Path) -> dict:
    """The saved adapter's rank, alpha and target modules, as PlannerConfig field names."""
    saved = json.loads((Path(adapter_dir) / "adapter_config.json").read_text())
    targets = saved["target_modules"]
    targets = [targets] if isinstance(targets, str) else targets  # peft saves one module as a string
    return {"lora_r": int(saved["r"]), "lora_alpha": int(saved["lora_alpha"]), "lora_targets": tuple(sorted(targets))}


def needs_widening(saved: dict, config) -> bool:
    """True when the config asks for another rank, alpha or set of modules than the saved adapter's.
    Raises ValueError, naming the values, when it asks for less than was saved."""
    wanted = {"lora_r": config.lora_r, "lora_alpha": config.lora_alpha,
              "lora_targets": tuple(sorted(config.lora_targets))}
    if wanted == saved:
        return False
    if wanted["lora_r"] < saved["lora_r"]:
        raise ValueError(f"lora_r={wanted['lora_r']} is below the saved adapter's r={saved['lora_r']}: "
                         f"an adapter can be widened from a checkpoint, not narrowed")
    dropped = sorted(set(saved["lora_targets"]) - set(wanted["lora_targets"]))
    if dropped:
        raise ValueError(f"lora_targets={list(config.lora_targets)!r} drops the saved adapter's modules {dropped!r}: "
                         f"an adapter can be widened from a checkpoint, not narrowed")
    return True


def widen_adapter(peft_llm, adapter_dir: Path, saved: dict, new_r: int, new_alpha: int) -> None:
    """Write the saved adapter in `adapter_dir` into `peft_llm`, a fresh peft model built with the
    larger LoraConfig (rank new_r, alpha new_alpha, a superset of the saved modules)."""
    from peft import get_peft_model_state_dict, set_peft_model_state_dict
    from safetensors.torch import load_file

    old = load_file(str(Path(adapter_dir) / "adapter_model.safetensors"))
    # The new adapter's tensors, in the saved file's naming (the embedding matrix is not part of it).
    fresh = get_peft_model_state_dict(peft_llm, save_embedding_layers=False)
    rescale = (saved["lora_alpha"] / saved["lora_r"]) / (new_alpha / new_r)
    r = saved["lora_r"]
    merged = {}
    for key, value in old.items():
        if key not in fresh:
            raise ValueError(f"saved adapter tensor {key!r} has no place in the widened adapter")
        target = fresh[key].detach().clone()
        if ".lora_A." in key:
            target[:r] = value.to(target.dtype)                          # (r_new, in): first r rows
        elif ".lora_B." in key:
            target.zero_()
            target[:, :r] = (value * rescale).to(target.dtype)           # (out, r_new): first r columns
        else:
            target = value.to(target.dtype)                               # the <ACT> row delta
        merged[key] = target
    result = set_peft_model_state_dict(peft_llm, merged)
    unexpected = getattr(result, "unexpected_keys", [])
    if unexpected:
        raise ValueError(f"widened adapter did not take the saved tensors {unexpected[:3]!r}")
