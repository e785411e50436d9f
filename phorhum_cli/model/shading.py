"""Shading network s(n, l) (paper §3): normals and illumination code -> non-negative shading."""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import ModelConfig


class ShadingNet(nn.Module):
    """s: (normals (N, 3), code (N, L)) -> shading (N, 3), ReLU output; shaded c = s * a."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d = 3 + cfg.illum_dim
        self.hidden = nn.ModuleList()
        for _ in range(cfg.shading_depth):
            self.hidden.append(nn.Linear(d, cfg.shading_width))
            d = cfg.shading_width
        self.out = nn.Linear(d, 3)
        nn.init.constant_(self.out.bias, 1.0)  # start near unit shading

    def forward(self, normals: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        h = torch.cat([normals, code], dim=-1)
        for layer in self.hidden:
            h = F.silu(layer(h))
        return F.relu(self.out(h))


class IlluminationHead(nn.Module):
    """l: U-Net bottleneck (B, Cb, h, w) -> illumination code (B, illum_dim).

    The paper uses the bottleneck "and further reduces its dimensionality": a 1x1 conv,
    global average pooling and a linear layer.
    """

    def __init__(self, bottleneck_channels: int, cfg: ModelConfig) -> None:
        super().__init__()
        mid = max(cfg.illum_dim * 4, 32)
        self.conv = nn.Conv2d(bottleneck_channels, mid, 1)
        self.fc = nn.Linear(mid, cfg.illum_dim)

    def forward(self, bottleneck: torch.Tensor) -> torch.Tensor:
        h = F.leaky_relu(self.conv(bottleneck), 0.2).mean(dim=(2, 3))  # (B, mid)
        return self.fc(h)
