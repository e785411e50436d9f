"""Feature extractor G (paper §3.4): a U-Net with Leaky ReLU, blur-pooling in the encoder and
bilinear resizing in the decoder. Its bottleneck also feeds the illumination code l."""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import ModelConfig


class BlurPool(nn.Module):
    """Anti-aliased stride-2 downsampling (Zhang 2019): a fixed [1 2 1]^2 blur, then subsample.

    Written here because torchvision / kornia are not dependencies and this is 6 lines.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        k = torch.tensor([1.0, 2.0, 1.0])
        k = (k[:, None] * k[None, :]) / 16.0
        self.register_buffer("kernel", k.expand(channels, 1, 3, 3).contiguous(), persistent=False)
        self.channels = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.pad(x, (1, 1, 1, 1), mode="reflect")
        return F.conv2d(x, self.kernel, stride=2, groups=self.channels)


def _convs(cin: int, cout: int, n: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(n):
        layers += [nn.Conv2d(cin if i == 0 else cout, cout, 3, padding=1), nn.LeakyReLU(0.2, inplace=True)]
    return nn.Sequential(*layers)


class UNet(nn.Module):
    """G: image (B, 3, H, W) -> features (B, feature_dim, H / 2^(L-1-D), ...) and bottleneck.

    L = len(enc_channels) encoder layers (all but the first downsample by 2) and
    D = len(dec_channels) decoder layers (each upsamples by 2 and concatenates the skip).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        enc = cfg.enc_channels
        self.enc = nn.ModuleList()
        self.pools = nn.ModuleList()
        cin = 3
        for i, c in enumerate(enc):
            self.pools.append(BlurPool(cin) if i > 0 else nn.Identity())
            self.enc.append(_convs(cin, c, cfg.convs_per_layer))
            cin = c
        self.dec = nn.ModuleList()
        for j, c in enumerate(cfg.dec_channels):
            skip = enc[len(enc) - 2 - j]
            self.dec.append(_convs(cin + skip, c, cfg.convs_per_layer))
            cin = c
        self.head = nn.Conv2d(cin, cfg.feature_dim, 1)
        self.bottleneck_channels = enc[-1]
        self.downsample = 2 ** (len(enc) - 1 - len(cfg.dec_channels))

    def forward(self, image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """image (B, 3, H, W) in [0, 1] -> (features (B, C, h, w), bottleneck (B, Cb, hb, wb))."""
        x = image * 2.0 - 1.0
        skips = []
        for pool, block in zip(self.pools, self.enc):
            x = block(pool(x))
            skips.append(x)
        bottleneck = x
        for j, block in enumerate(self.dec):
            skip = skips[len(skips) - 2 - j]
            x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            x = block(torch.cat([x, skip], dim=1))
        return self.head(x), bottleneck
