"""The implicit field f (paper §3): MLP (z_x, gamma(x)) -> (signed distance d, albedo a)."""
from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import ModelConfig


def positional_encoding(x: torch.Tensor, n_freqs: int) -> torch.Tensor:
    """Basic Fourier features (Tancik et al. 2020): (..., 3) -> (..., 3 + 6 n_freqs)."""
    if n_freqs == 0:
        return x
    freqs = (2.0 ** torch.arange(n_freqs, device=x.device, dtype=x.dtype)) * math.pi
    xf = x[..., None, :] * freqs[:, None]  # (..., F, 3)
    xf = xf.flatten(-2)  # (..., 3F)
    return torch.cat([x, torch.sin(xf), torch.cos(xf)], dim=-1)


def body_input_dim(cfg: ModelConfig) -> int:
    """Channels :func:`body_inputs` adds to f's input."""
    return 1 + 3 + 3 + 6 * cfg.body_pe_freqs


def body_inputs(body: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """Body features (N, 7) [d (m), n, r (m)] -> f's body inputs (N, body_input_dim):
    10 d (decimetres, so a typical garment offset is ~0.1-1), the normal, and the Fourier
    encoding of the rest-pose coordinates (r / 1 m: the body spans about [-0.9, 0.9])."""
    return torch.cat([10.0 * body[:, :1], body[:, 1:4], positional_encoding(body[:, 4:7], cfg.body_pe_freqs)], dim=-1)


class ImplicitField(nn.Module):
    """f: (features (N, C), normalised points (N, 3)) -> (sdf (N,), albedo (N, 3)).

    ``mlp_depth`` Swish layers of ``mlp_width`` with the input concatenated again at the
    middle layer (the paper's skip connection). The last layer is initialised so that the
    SDF starts as an upright ellipsoid (geometric initialisation, after Atzmon & Lipman 2020), which keeps early
    sphere tracing and the eikonal term meaningful.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        in_dim = cfg.feature_dim + 3 + 6 * cfg.pe_freqs
        if cfg.prior == "body":  # + body features, appended last (see body_inputs)
            in_dim += body_input_dim(cfg)
        self.in_dim = in_dim
        self.skip_at = cfg.mlp_depth // 2
        layers = []
        d = in_dim
        for i in range(cfg.mlp_depth):
            if i == self.skip_at:
                d += in_dim
            layers.append(nn.Linear(d, cfg.mlp_width))
            d = cfg.mlp_width
        self.layers = nn.ModuleList(layers)
        self.out = nn.Linear(cfg.mlp_width, 4)
        # Geometric init: sdf(x) ~ |x_norm| * s - r at start, via a small last layer and a bias.
        nn.init.normal_(self.out.weight, 0.0, 1e-3)
        nn.init.zeros_(self.out.bias)
        self.register_buffer("axes", torch.tensor(cfg.prior_axes, dtype=torch.float32), persistent=False)
        self.residual_scale = 1.0
        """1: the SDF is prior + f; 0: the prior alone (evaluation of what f adds; not saved)."""

    def forward(self, feats: torch.Tensor, xn: torch.Tensor, x_metric: torch.Tensor,
                center: torch.Tensor, body: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """feats (N, C), xn (N, 3) normalised, x_metric (N, 3) metres, body (N, 7) body features
        [d, n, r] (prior ``body`` only) -> (sdf (N,), albedo (N, 3))."""
        parts = [feats, positional_encoding(xn, self.cfg.pe_freqs)]
        if self.cfg.prior == "body":
            if body is None:
                raise ValueError("a body-prior field needs body features (Encoding.body)")
            parts.append(body_inputs(body, self.cfg))
        h0 = torch.cat(parts, dim=-1)  # (N, in_dim)
        h = h0
        for i, layer in enumerate(self.layers):
            if i == self.skip_at:
                h = torch.cat([h, h0], dim=-1) / math.sqrt(2.0)
            h = F.silu(layer(h))
        o = self.out(h)  # (N, 4)
        # The ellipsoid prior is an additive, analytic term: the network learns the residual.
        # (|q| - 1) * min(axes) with q = (x - c) / axes: a smooth approximation of the
        # ellipsoid's SDF, exact on its surface and within a factor max/min of it elsewhere.
        res = o[:, 0]
        if self.cfg.prior == "body":
            prior = body[:, 0]  # signed distance to the fitted body (m)
            r = self.cfg.body_residual
            res = r * torch.tanh(res / r)
        else:
            q = (x_metric - center) / self.axes
            prior = (q.norm(dim=-1) - 1.0) * self.axes.min()
        sdf = self.residual_scale * res + prior
        albedo = torch.sigmoid(o[:, 1:])
        return sdf, albedo
