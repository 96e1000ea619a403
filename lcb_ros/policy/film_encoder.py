"""The policy's image encoder: conv stages modulated by the latent (FiLM), keypoints and pooling.

Shared by the pushing policy (modeling_policy.py) and the Panda policy (modeling_panda_policy.py),
one encoder per camera. `FiLMEncoder.latent_code(z)` is what the encoder reads from z alone, so a
caller whose z changes more slowly than its frames computes it once per latent.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from lcb_ros.policy.configuration_policy import PolicyConfig


def pixel_grid(height: int, width: int) -> torch.Tensor:
    """(2, height, width): x then y pixel-centre coordinates in [-1, 1]."""
    ys = torch.linspace(-1.0, 1.0, height)
    xs = torch.linspace(-1.0, 1.0, width)
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"))


def conv_output_size(size: int, kernel: int, stride: int) -> int:
    return (size + 2 * (kernel // 2) - kernel) // stride + 1


class SpatialSoftmax(nn.Module):
    """(B, K, h, w) feature maps -> (B, 2K) expected (x, y) in [-1, 1] under a per-map softmax
    (all K x values, then all K y values); with init_scale > 0 the maps are multiplied by a
    learned positive scale first. `height` x `width` is the map size the coordinates are kept
    for (other sizes work too, with the grid built per call)."""

    def __init__(self, init_scale: float = 0.0, height: int = 0, width: int = 0):
        super().__init__()
        self.log_scale = nn.Parameter(torch.tensor(float(init_scale)).log()) if init_scale > 0 else None
        # Not saved: a function of the map size. One (h*w, 2) matmul replaces two reductions per axis.
        self.register_buffer("coords", pixel_grid(height, width).flatten(1).T.contiguous(), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.log_scale is not None:
            x = x * self.log_scale.exp()
        expected = x.flatten(2).softmax(-1) @ self.coordinates(x)         # (B, K, 2)
        return expected.transpose(1, 2).flatten(1)                         # (B, 2K)

    def coordinates(self, x: torch.Tensor) -> torch.Tensor:
        """(h*w, 2) pixel coordinates (x, y) of (B, C, h, w) maps, in flattened map order."""
        h, w = x.shape[-2:]
        if self.coords.shape[0] == h * w:
            return self.coords
        return pixel_grid(h, w).flatten(1).T.to(x)


class FiLMEncoder(nn.Module):
    """Conv stages, each followed by FiLM(z); returns keypoints and pooled features."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.convs = nn.ModuleList()
        self.norms = nn.ModuleList()
        self.coord_channels = config.coord_channels
        in_ch = 5 if config.coord_channels else 3
        h, w = config.image_height, config.image_width                    # each stage's output size
        for i, (ch, stride) in enumerate(zip(config.conv_channels, config.conv_strides)):
            k = 5 if i == 0 else 3
            self.convs.append(nn.Conv2d(in_ch, ch, k, stride=stride, padding=k // 2))
            self.norms.append(nn.GroupNorm(min(8, ch), ch))
            in_ch = ch
            h, w = conv_output_size(h, k, stride), conv_output_size(w, k, stride)
        self.channels = list(config.conv_channels)
        # Zero-init so FiLM starts as identity (gamma = 1 + 0, beta = 0).
        self.film = nn.Linear(config.latent_dim, 2 * sum(self.channels))
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.keypoint_conv = nn.Conv2d(in_ch, config.num_keypoints, 1)
        self.spatial_softmax = SpatialSoftmax(config.keypoint_scale, h, w)
        if self.coord_channels:  # not saved: a function of the image size
            self.register_buffer("coord_grid", pixel_grid(config.image_height, config.image_width)[None],
                                 persistent=False)                          # (1, 2, H, W)
        self.out_dim = 2 * config.num_keypoints + in_ch
        self.num_queries = config.num_queries
        if config.num_queries:
            self.query = nn.Linear(config.latent_dim, config.num_queries * in_ch)
            self.key_conv = nn.Conv2d(in_ch, in_ch, 1)
            self.out_dim += config.num_queries * (2 + in_ch)

    def forward(self, image: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """image (B, 3, H, W), standardised latent (B, latent_dim) -> (B, out_dim)."""
        return self.encode(image, self.latent_code(latent))

    def latent_code(self, latent: torch.Tensor) -> dict[str, torch.Tensor]:
        """What the encoder reads from z alone: per stage i the norm's scale and shift with FiLM
        folded in (`film_scale{i}`, `film_shift{i}`, (B, C_i) each), and the attention queries."""
        film = self.film(latent).split([c for c in self.channels for _ in (0, 1)], dim=-1)
        code = {}
        for i, norm in enumerate(self.norms):
            gamma, beta = film[2 * i], film[2 * i + 1]                     # (B, C_i) each
            # GroupNorm's affine, then FiLM x * (1 + gamma) + beta, as one affine.
            code[f"film_scale{i}"] = norm.weight * (1 + gamma)             # (B, C_i)
            code[f"film_shift{i}"] = norm.bias * (1 + gamma) + beta        # (B, C_i)
        if self.num_queries:
            code["query"] = self.query(latent).view(len(latent), self.num_queries, -1)  # (B, Q, C)
        return code

    def encode(self, image: torch.Tensor, code: dict[str, torch.Tensor]) -> torch.Tensor:
        """image (B, 3, H, W) + latent_code(z) -> (B, out_dim) keypoints, pooled features, attention."""
        x = image                                                          # (B, 3, H, W)
        for i, (conv, norm) in enumerate(zip(self.convs, self.norms)):
            x = conv(x) if i or not self.coord_channels else self._first_conv_with_coords(x)
            x = F.relu(self._film_norm(norm, x, code[f"film_scale{i}"], code[f"film_shift{i}"]))  # (B, C_i, h_i, w_i)
        keypoints = self.spatial_softmax(self._keypoint_maps(x))           # (B, 2K)
        pooled = x.mean(dim=(2, 3))                                        # (B, C_last)
        parts = [keypoints, pooled]
        if self.num_queries:
            parts.append(self._attend(x, code["query"]))                   # (B, Q * (2 + C))
        return torch.cat(parts, dim=1)                                     # (B, out_dim)

    def _first_conv_with_coords(self, image: torch.Tensor) -> torch.Tensor:
        """conv(cat(image, coordinate channels)) as conv(image) + conv(coordinates): the second
        term is the same map for every sample, so it runs once per batch (and a frozen trace
        folds it into a constant)."""
        conv, grid = self.convs[0], self.coord_grid
        if grid.shape[-2:] != image.shape[-2:]:
            grid = pixel_grid(*image.shape[-2:])[None].to(image)
        x = F.conv2d(image, conv.weight[:, :3], conv.bias, conv.stride, conv.padding)
        return x + F.conv2d(grid, conv.weight[:, 3:], None, conv.stride, conv.padding)

    def _keypoint_maps(self, x: torch.Tensor) -> torch.Tensor:
        """keypoint_conv (1x1) as one matrix product: (B, C, h, w) -> (B, K, h, w). At batch 1 the
        convolution took a slow generic path, three times the product's time."""
        b, c, h, w = x.shape
        weight = self.keypoint_conv.weight.view(-1, c)                     # (K, C)
        maps = weight @ x.flatten(2) + self.keypoint_conv.bias[:, None]    # (B, K, h*w)
        return maps.view(b, -1, h, w)

    @staticmethod
    def _film_norm(norm: nn.GroupNorm, x: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        """GroupNorm with a per-sample affine (B, C). With one sample (the control loop) the affine
        is the norm's own, which saves two passes over the feature map."""
        if x.shape[0] == 1:
            return F.group_norm(x, norm.num_groups, scale[0], shift[0], norm.eps)
        return F.group_norm(x, norm.num_groups, None, None, norm.eps) * scale[:, :, None, None] + shift[:, :, None, None]

    def _attend(self, x: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        c = x.shape[1]                                                     # q: (B, Q, C)
        keys = self.key_conv(x).flatten(2)                                 # (B, C, hw)
        attn = (q @ keys / c ** 0.5).softmax(-1)                           # (B, Q, hw)
        where = attn @ self.spatial_softmax.coordinates(x)                 # (B, Q, 2)
        what = attn @ x.flatten(2).transpose(1, 2)                         # (B, Q, C)
        return torch.cat([where, what], dim=-1).flatten(1)                 # (B, Q * (2 + C))


def random_shift(images: torch.Tensor, pad: int) -> torch.Tensor:
    """Shift each image by up to `pad` pixels (replicate padding, then a random crop), per sample."""
    b, c, h, w = images.shape
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")        # (B, C, H+2p, W+2p)
    ox = torch.randint(0, 2 * pad + 1, (b,), device=images.device)
    oy = torch.randint(0, 2 * pad + 1, (b,), device=images.device)
    rows = (oy[:, None] + torch.arange(h, device=images.device)[None])    # (B, H)
    cols = (ox[:, None] + torch.arange(w, device=images.device)[None])    # (B, W)
    idx_b = torch.arange(b, device=images.device)[:, None, None]
    out = padded.permute(0, 2, 3, 1)[idx_b, rows[:, :, None], cols[:, None, :]]  # (B, H, W, C)
    return out.permute(0, 3, 1, 2)
