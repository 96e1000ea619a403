"""From-scratch vision encoder + projector: image -> rows*cols embeddings in the LLM's space.

No pretrained vision encoder is available offline, so a small CNN is trained on simulator frames
together with the LoRA; its pooled grid cells are projected (LLaVA-style two-layer MLP) to the
LLM hidden size and spliced at the `<image>` placeholders.
"""
from __future__ import annotations

import torch
from torch import nn


class VisionEncoder(nn.Module):
    def __init__(self, image_height: int, image_width: int, channels: tuple, grid: tuple):
        super().__init__()
        self.image_height, self.image_width = image_height, image_width
        layers, c_in = [], 3
        for c_out in channels:
            layers += [nn.Conv2d(c_in, c_out, 3, stride=2, padding=1), nn.GroupNorm(1, c_out), nn.GELU()]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool2d(grid)
        self.out_dim = c_in

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) float in [0, 1] -> (B, rows*cols, C) features."""
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, self.image_height, self.image_width):
            raise ValueError(f"expected images of shape (B, 3, {self.image_height}, {self.image_width}), "
                             f"got {tuple(images.shape)}")
        x = self.convs(images * 2.0 - 1.0)  # (B, C, H/2^k, W/2^k)
        x = self.pool(x)                    # (B, C, rows, cols)
        return x.flatten(2).transpose(1, 2)  # (B, rows*cols, C)


class Projector(nn.Module):
    def __init__(self, in_dim: int, hidden_size: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden_size), nn.GELU(), nn.Linear(hidden_size, hidden_size))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features)  # (B, N, hidden)
