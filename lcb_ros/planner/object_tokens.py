"""Object tokens: the pushing policy's block detector as a second, pretrained vision tower.

Why: the from-scratch CNN's 2×4 pooled grid cannot say *which* block is nearest a corner, and the
reasoning and sort tasks turn on exactly that. LLaVA gets such perception from a pretrained CLIP;
the analogue here is the policy's block slots, trained on the simulator to put one keypoint on
each block of the 8-block set (`PolicyModel.block_slot_xy`; 0.4 cm mean error on the first
frames of reasoning episodes, and the detected block nearest the task's corner is the task's block
in 40 of 40: `benchmarks/block_detection.py`). The planner keeps a frozen copy of that detector and
turns each detected block into one embedding: MLP([one-hot identity, table xy]) -> LLM space. These
`num_block_slots` embeddings follow the grid's at the `<image>` placeholders.

Status: an option, not in the shipped planner. Trained so far it has not learned to read the
tokens well enough (docs/architecture.md, "Reasoning and the planner's perception").

The copy is saved inside the planner checkpoint (`object_tokens.detector.*`), so a planner needs no
policy at run time; its PolicyConfig is `PlannerConfig.detector`.
"""
from __future__ import annotations

import torch
from torch import nn

# The detector is FiLM-conditioned; it is run under this instruction's text embedding.
REFERENCE_INSTRUCTION = "push the red moon to the blue cube"


class ObjectTokens(nn.Module):
    def __init__(self, detector_config: dict, hidden_size: int):
        super().__init__()
        from lcb_ros.policy import PolicyConfig, PolicyModel

        config = PolicyConfig.from_dict(dict(detector_config))
        if not config.num_block_slots:
            raise ValueError(f"the object-token detector needs block slots; its config has "
                             f"num_block_slots={config.num_block_slots!r}")
        self.detector = PolicyModel(config).requires_grad_(False)
        self.num_slots = config.num_block_slots
        self.register_buffer("reference_latent", torch.zeros(config.latent_dim))
        self.register_buffer("identity", torch.eye(self.num_slots))
        self.embed = nn.Sequential(nn.Linear(self.num_slots + 2, hidden_size), nn.GELU(),
                                   nn.Linear(hidden_size, hidden_size))
        # zero output at first: added to a trained planner, the new tokens start out inert
        nn.init.zeros_(self.embed[2].weight)
        nn.init.zeros_(self.embed[2].bias)

    def train(self, mode: bool = True):
        super().train(mode)
        self.detector.eval()   # frozen, always the run-time detector
        return self

    @torch.no_grad()
    def load_detector(self, policy, reference_latent: torch.Tensor) -> None:
        """Copy a trained policy's weights into the detector and set its conditioning latent."""
        self.detector.load_state_dict(policy.state_dict())
        self.reference_latent.copy_(torch.as_tensor(reference_latent, dtype=torch.float32).reshape(-1))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] at the planner's size -> (B, S, hidden)."""
        b = images.shape[0]
        with torch.no_grad():
            rgb = images.float().permute(0, 2, 3, 1) * 255.0                  # (B, H, W, 3)
            latent = self.reference_latent.expand(b, -1)                      # (B, latent_dim)
            slots = self.detector.block_slot_xy(rgb, latent)                   # (B, S, 2) normalised
        ids = self.identity.expand(b, -1, -1)                                 # (B, S, S)
        return self.embed(torch.cat([ids, slots], -1))                        # (B, S, hidden)
