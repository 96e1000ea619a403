"""The three LCB loss terms and the alignment metric.

L = λ1·L_policy(π_θ, o_t, a_t, z_ACT) + λ2·L_LM + λ3·L_CLIP(z_ACT, g_txt) + λ4·L_align(z_ACT, g_txt)
L_LM is computed inside LCBPlanner.forward (next-token CE on the assistant turn). L_align is this
project's addition to the paper's three terms (docs/architecture.md, "Training the planner").
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def _same_target_mask(target_ids: torch.Tensor) -> torch.Tensor:
    """(B, B) True where two samples share the ground-truth instruction, off the diagonal: such
    pairs are not negatives of each other."""
    same = target_ids[:, None] == target_ids[None, :]
    return same & ~torch.eye(len(target_ids), dtype=torch.bool, device=target_ids.device)


def clip_loss(z: torch.Tensor, g: torch.Tensor, target_ids: torch.Tensor, temperature: float) -> torch.Tensor:
    """Symmetric InfoNCE between z_ACT (B, D) and text embeddings g (B, D), in-batch negatives."""
    if z.shape != g.shape or z.ndim != 2:
        raise ValueError(f"z and g must both be (B, D), got {tuple(z.shape)} and {tuple(g.shape)}")
    logits = F.normalize(z.float(), dim=-1) @ F.normalize(g.float(), dim=-1).T / temperature  # (B, B)
    logits = logits.masked_fill(_same_target_mask(target_ids), float("-inf"))
    labels = torch.arange(len(z), device=z.device)
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))


def alignment_loss(z: torch.Tensor, g: torch.Tensor, scale: torch.Tensor | None) -> torch.Tensor:
    """Mean squared error between z_ACT and g_txt in the policy's standardised latent space (scale =
    its per-dimension latent std): the distance the policy's FiLM layers actually see. CLIP alone
    only ranks z_ACT among the batch, which leaves it far from g_txt in that space."""
    if z.shape != g.shape or z.ndim != 2:
        raise ValueError(f"z and g must both be (B, D), got {tuple(z.shape)} and {tuple(g.shape)}")
    diff = z.float() - g.float()                                       # (B, D)
    if scale is not None:
        diff = diff / scale
    return (diff ** 2).mean()


def policy_loss(policy, policy_batch: dict, z: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """Behaviour cloning through the policy with z_ACT as its conditioning (gradients reach z)."""
    return policy({**policy_batch, "latent": z.float()})


@torch.no_grad()
def retrieval_top1(z: torch.Tensor, g: torch.Tensor, target_ids: torch.Tensor) -> float:
    """Share of samples whose nearest text embedding (cosine) is the right instruction; ties with
    samples of the same instruction count as right."""
    sims = F.normalize(z.float(), dim=-1) @ F.normalize(g.float(), dim=-1).T   # (B, B)
    best = sims.argmax(1)                                                        # (B,)
    return float((target_ids[best] == target_ids).float().mean())
