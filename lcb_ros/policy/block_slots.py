"""Block slots: per-block detection in the policy's encoder, and a language selection over them.

The first `num_block_slots` spatial-softmax keypoints of the encoder are trained (from the
simulator's block positions, training time only) to sit on the blocks of the 8-block set, one
keypoint per block identity (sim_bridge.constants.BLOCKS_8 order). A shared MLP maps each
keypoint's image coordinates to the table plane. z then picks two slots with a softmax each --
the block to move and the block it is referred to -- so "which block" is a choice among eight
detected objects rather than something the action error has to teach the convolutions.

Why: with FiLM + free keypoints alone, the goal head still missed the named block by 5-7 cm after
1.5k steps (held-out probe), which is more than the 5 cm a block-to-block push is allowed.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


class BlockSlots(nn.Module):
    """keypoints (B, S, 2) in [-1, 1] image coordinates + the selection z makes -> features, slots.
    The selection depends on z alone (`selection`), so a caller holding z fixed computes it once."""

    def __init__(self, num_slots: int, latent_dim: int, width: int = 64):
        super().__init__()
        self.num_slots = num_slots
        self.to_table = nn.Sequential(nn.Linear(2, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU(),
                                      nn.Linear(width, 2))
        self.select = nn.Linear(latent_dim, 2 * num_slots)
        self.out_dim = 2 * num_slots + 4 + 2 * num_slots

    def selection(self, latent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """standardised z (B, latent_dim) -> (logits, probabilities) (B, 2, S): moved, reference."""
        logits = self.select(latent).view(len(latent), 2, self.num_slots)  # (B, 2, S)
        return logits, logits.softmax(-1)

    def forward(self, keypoints: torch.Tensor, probs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """keypoints (B, S, 2) + selection probabilities (B, 2, S) -> (features (B, out_dim),
        slots (B, S, 2) normalised table xy)."""
        slots = self.to_table(keypoints)                                   # (B, S, 2)
        picked = probs @ slots                                             # (B, 2, 2): moved, reference
        return torch.cat([slots.flatten(1), picked.flatten(1), probs.flatten(1)], 1), slots


def slot_losses(slots: torch.Tensor, logits: torch.Tensor, blocks_n: torch.Tensor,
                moved_n: torch.Tensor | None) -> tuple[torch.Tensor, dict]:
    """Detection MSE over present blocks + cross-entropy of the moved-block choice.

    slots (B, S, 2), blocks_n (B, S, 2) targets in the same normalised units (NaN = absent);
    logits (B, 2, S); moved_n (B, 2) normalised xy of the block the expert moves (NaN = none): its
    slot is the present block nearest to it.
    """
    present = torch.isfinite(blocks_n).all(-1)                            # (B, S)
    if not present.any():
        zero = slots.sum() * 0
        return zero, {}
    det = F.mse_loss(slots[present], blocks_n[present])
    logs = {"slot_mse": det.detach().item()}
    loss = det
    if moved_n is not None:
        known = torch.isfinite(moved_n).all(-1) & present.any(-1)         # (B,)
        if known.any():
            dist = (blocks_n[known] - moved_n[known, None, :]).norm(dim=-1)  # (b, S)
            dist = torch.where(present[known], dist, torch.full_like(dist, float("inf")))
            ce = F.cross_entropy(logits[known, 0], dist.argmin(-1))
            loss = loss + ce
            with torch.no_grad():
                logs["select_acc"] = (logits[known, 0].argmax(-1) == dist.argmin(-1)).float().mean().item()
            logs["select_ce"] = ce.detach().item()
    return loss, logs
