"""Pixel access b(G(I), pi(x)): read a feature map at continuous image positions.

Three interpolations of the same map (``ModelConfig.feature_interp``):

* ``bilinear`` (the paper): C0. Its derivative jumps at every row and column of texel centres,
  so the SDF's gradient does too: flat-shaded square cells in the normals, kinks in meshes.
* ``bicubic`` (Keys' cubic convolution, a = -0.75, torch's): C1 and interpolating, but its
  negative lobes sharpen, so texel-to-texel variation of the map comes out as ripples.
* ``bspline`` (uniform cubic B-spline over the texels as control points): C2, positive weights
  (no overshoot); it approximates rather than interpolates, a [1 4 1] / 6 blur at texel centres.
  Evaluated with four bilinear reads (Sigg & Hadwiger 2005, "Fast third-order texture
  filtering"), so it costs about what bicubic costs and autograd gives exact derivatives.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def sample_map(features: torch.Tensor, uv: torch.Tensor, mode: str) -> torch.Tensor:
    """features (B, C, h, w), uv (B, N, 2) NDC in [-1, 1] (align_corners=False, border
    padding) -> (B, N, C) read with ``mode`` ("bilinear" | "bicubic" | "bspline")."""
    if mode == "bspline":
        return _bspline(features, uv)
    if mode not in ("bilinear", "bicubic"):
        raise ValueError(f"mode {mode!r} is not bilinear, bicubic or bspline")
    f = F.grid_sample(features, uv[:, :, None, :], mode=mode, padding_mode="border",
                      align_corners=False)  # (B, C, N, 1)
    return f[..., 0].transpose(1, 2)  # (B, N, C)


def _bspline(features: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    B, C, h, w = features.shape
    N = uv.shape[1]
    size = uv.new_tensor([w, h])
    x = ((uv + 1.0) * size - 1.0) / 2.0  # (B, N, 2) texel coordinates (texel k's centre at k)
    i = torch.floor(x)
    t = x - i
    t2 = t * t
    t3 = t2 * t
    # the four B-spline weights per axis, paired into two bilinear reads: g0 = w0 + w1 at
    # i - 1 + w1 / g0 (between texels i - 1 and i), g1 = w2 + w3 at i + 1 + w3 / g1
    w1 = (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0
    w3 = t3 / 6.0
    g1 = (-2.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) / 6.0  # w2 + w3
    g0 = 1.0 - g1
    pos = torch.stack([i - 1.0 + w1 / g0, i + 1.0 + w3 / g1], dim=-2)  # (B, N, 2 reads, 2 axes)
    ndc = (2.0 * pos + 1.0) / size - 1.0
    g = torch.stack([g0, g1], dim=-2)  # (B, N, 2 reads, 2 axes)
    grid = torch.stack([ndc[:, :, None, :, 0].expand(B, N, 2, 2),
                        ndc[:, :, :, None, 1].expand(B, N, 2, 2)], dim=-1).reshape(B, N, 4, 2)  # (B, N, 4, 2)
    weight = (g[:, :, :, None, 1] * g[:, :, None, :, 0]).reshape(B, N, 4)  # (B, N, 4) = gy * gx
    f = F.grid_sample(features, grid, mode="bilinear", padding_mode="border",
                      align_corners=False)  # (B, C, N, 4)
    return torch.einsum("bcnk,bnk->bnc", f, weight)  # (B, N, C)
