"""Pixel access b(G(I), pi(x)): read a feature map at continuous image positions.

Three interpolations of the same map (``ModelConfig.feature_interp``):

* ``bilinear`` (the paper): C0. Its derivative jumps at every row and column of texel centres,
  so the SDF's gradient does too: flat-shaded square cells in the normals, kinks in meshes.
* ``bicubic`` (Keys' cubic convolution, a = -0.75, torch's): C1 and interpolating, but its
  negative lobes sharpen, so texel-to-texel variation of the map comes out as ripples.
* ``bspline`` (uniform cubic B-spline over the texels as control points): C2, positive weights
  (no overshoot); it approximates rather than interpolates, a [1 4 1] / 6 blur at texel centres.
  Two evaluations of the same function (tests check they agree): a fused 16-tap gather for
  frozen features (inference), and four bilinear reads (Sigg & Hadwiger 2005, "Fast third-order
  texture filtering") for features being trained, whose eikonal loss needs a double backward.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def sample_map(features: torch.Tensor, uv: torch.Tensor, mode: str, training: bool = False) -> torch.Tensor:
    """features (B, C, h, w), uv (B, N, 2) NDC in [-1, 1] (align_corners=False, border
    padding) -> (B, N, C) read with ``mode`` ("bilinear" | "bicubic" | "bspline").
    ``training``: the read must allow a double backward (below) even if the map is frozen."""
    if mode == "bspline":
        # Frozen features (inference: meshing, normals) take the fused gather; features that
        # train need the eikonal loss's double backward, which only the bilinear reads have
        # (so does a frozen map in training, e.g. ``train_only``: the points' gradient).
        if features.requires_grad or training:
            return _bspline_reads(features, uv)
        return _bspline_gather(features, uv)
    if mode not in ("bilinear", "bicubic"):
        raise ValueError(f"mode {mode!r} is not bilinear, bicubic or bspline")
    f = F.grid_sample(features, uv[:, :, None, :], mode=mode, padding_mode="border",
                      align_corners=False)  # (B, C, N, 1)
    return f[..., 0].transpose(1, 2)  # (B, N, C)


_BSPLINE = torch.tensor([[-1.0, 3.0, -3.0, 1.0],
                         [3.0, -6.0, 3.0, 0.0],
                         [-3.0, 0.0, 3.0, 0.0],
                         [1.0, 4.0, 1.0, 0.0]], dtype=torch.float64) / 6.0
"""[t^3, t^2, t, 1] @ _BSPLINE = the weights of texels i - 1 .. i + 2 at x = i + t."""


def _bspline_gather(features: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """The B-spline as one fused 16-tap weighted gather (``embedding_bag``): no (B, C, N, 4)
    intermediate, about the cost of a bicubic read, differentiable once in ``uv`` (normals);
    torch has no double backward for its per-sample weights (the eikonal loss needs one).
    Few, large tensor ops on purpose: on a busy 2-core machine each op costs ~8 ms."""
    B, C, h, w = features.shape
    N = uv.shape[1]
    half = uv.new_tensor([w / 2.0, h / 2.0])
    x = torch.addcmul(half - 0.5, uv, half)  # (B, N, 2) texel coordinates (texel k's centre at k)
    i = torch.floor(x)
    t = x - i
    t2 = t * t
    m = _BSPLINE.to(uv)
    basis = torch.stack([t2 * t, t2, t], dim=-1) @ m[:3] + m[3]  # (B, N, 2, 4)
    hi = torch.tensor([[w - 1], [h - 1]], dtype=torch.int32, device=uv.device)
    taps = torch.clamp(i.int()[..., None] + torch.arange(-1, 3, dtype=torch.int32, device=uv.device),
                       min=torch.zeros_like(hi), max=hi)  # (B, N, 2, 4) texel columns, rows
    idx = taps[:, :, 1, :, None] * w + taps[:, :, 0, None, :]  # (B, N, 4, 4) row-major texel index
    if B > 1:
        idx = idx + (torch.arange(B, dtype=torch.int32, device=uv.device) * (h * w))[:, None, None, None]
    wts = basis[:, :, 1, :, None] * basis[:, :, 0, None, :]  # (B, N, 4, 4) = wy * wx
    table = features.permute(0, 2, 3, 1).reshape(B * h * w, C)  # (Bhw, C); a view if channels-last
    out = F.embedding_bag(idx.reshape(B * N, 16), table, per_sample_weights=wts.reshape(B * N, 16),
                          mode="sum")  # (BN, C)
    return out.view(B, N, C)


def _bspline_reads(features: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """The B-spline as four bilinear reads (twice differentiable: training)."""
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
