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


def bf16_native() -> bool:
    """Whether this CPU multiplies bfloat16 natively (oneDNN's check: AVX512-BF16 or AMX);
    without it bfloat16 products are emulated and slower than float32."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


FROZEN_CHUNK = 8192
"""Points per chunk of the no-grad field: (8192, 256) layers run at MKL's full speed here and the
buffers (~15 MB for ``small``) stay small."""


def _write_pe(out: torch.Tensor, col: int, x: torch.Tensor, n_freqs: int, tmp: torch.Tensor) -> int:
    """:func:`positional_encoding` of x (n, 3) written into out[:, col:col + 3 + 6 n_freqs];
    tmp (n, n_freqs, 3) scratch. Returns the next free column."""
    out[:, col:col + 3].copy_(x)
    col += 3
    if n_freqs == 0:
        return col
    freqs = (2.0 ** torch.arange(n_freqs, device=x.device, dtype=x.dtype)) * math.pi
    xf = torch.mul(x[:, None, :], freqs[:, None], out=tmp).view(len(x), 3 * n_freqs)  # (n, 3F)
    torch.sin(xf, out=out[:, col:col + 3 * n_freqs])
    torch.cos(xf, out=out[:, col + 3 * n_freqs:col + 6 * n_freqs])
    return col + 6 * n_freqs


def body_input_dim(cfg: ModelConfig) -> int:
    """Channels :func:`body_inputs` adds to f's input."""
    return 1 + 3 + 3 + 6 * cfg.body_pe_freqs


def body_inputs(body: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """Body features (N, 7) [d (m), n, r (m)] -> f's body inputs (N, body_input_dim):
    10 d (decimetres, so a typical garment offset is ~0.1-1), the normal, and the Fourier
    encoding of the rest-pose coordinates (r / 1 m: the body spans about [-0.9, 0.9])."""
    return torch.cat([10.0 * body[:, :1], body[:, 1:4], positional_encoding(body[:, 4:7], cfg.body_pe_freqs)], dim=-1)


ARM_X = (0.17, 0.23)
"""|x| (m, rest pose) over which :func:`arm_weight` rises from 0 to 1: on Anny's centred A-pose
mean body no vertex that Anny's arm bones (clavicle to lower arm) do not carry lies beyond
|x| = 0.165 above the hips, and every arm vertex but the shoulder's lies beyond 0.18."""
ARM_Z = (-0.05, 0.05)
"""Rest-pose height (m) over which :func:`arm_weight` rises: the hands hang down to z = 0.05,
the hips and legs, as wide as 0.22 at the feet, lie below it."""


def arm_weight(rest: torch.Tensor) -> torch.Tensor:
    """Rest-pose coordinates (N, 3) of body points (Anny's A-pose frame, centred: x the person's
    left, z up; ``body.field``) -> (N,) in [0, 1]: 1 on the arms and hands, 0 on the torso,
    head and legs, smooth in between."""
    def ramp(v: torch.Tensor, lo: float, hi: float) -> torch.Tensor:
        t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
        return t * t * (3.0 - 2.0 * t)

    return ramp(rest[:, 0].abs(), *ARM_X) * ramp(rest[:, 2], *ARM_Z)


ARM_BACK = (0.2, 0.6)
"""n . x/|x| (the nearest body point's normal against the camera ray) over which
``ModelConfig.body_residual_arms_back`` fades the arms' bound in: 0 where the body faces the camera
or is seen edge-on (a hand reaching forward, an object held in front or beside it), 1 where it
faces away (the fin a network grows behind a forearm, which no silhouette shows)."""


def back_weight(normal: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Body normals (N, 3) at the nearest body points and the points x (N, 3) in the camera frame
    (camera at the origin) -> (N,) in [0, 1]: 1 where the body faces away from the camera."""
    lo, hi = ARM_BACK
    cos = (normal * x).sum(-1) / x.norm(dim=-1).clamp(min=1e-6)
    t = ((cos - lo) / (hi - lo)).clamp(0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def bound_residual(res: torch.Tensor, cfg: ModelConfig, rest: torch.Tensor | None = None,
                   normal: torch.Tensor | None = None, x: torch.Tensor | None = None) -> torch.Tensor:
    """f's raw SDF residual (N,) -> bounded (N,): r tanh(f / r) with r = ``body_residual`` where
    f grows the body (f < 0: clothing, hair), c tanh(f / c) with c = ``body_carve`` where it
    carves into it (f > 0). Both have slope 1 at 0, so the bound is C1 and changes nothing for
    small residuals; with c < r the network cannot remove more than c of the fitted body.
    With ``body_residual_arms`` and the nearest body points' rest-pose coordinates ``rest``
    (N, 3), r falls to that bound on the arms (:func:`arm_weight`), per point; with
    ``body_residual_arms_back`` as well, only where the nearest body point faces away from the
    camera (:func:`back_weight` of its body ``normal`` (N, 3) and the point ``x`` (N, 3), camera
    frame; without them the arms' bound applies all round)."""
    r = cfg.body_residual
    c = cfg.carve_bound
    if cfg.body_residual_arms and rest is not None:
        w = arm_weight(rest)  # (N,)
        if cfg.body_residual_arms_back and normal is not None and x is not None:
            w = w * back_weight(normal, x)
        r = r + w * (cfg.body_residual_arms - r)  # (N,)
    elif c == r:
        return r * torch.tanh(res / r)
    return torch.where(res > 0, c * torch.tanh(res / c), r * torch.tanh(res / r))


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
        self.frozen_bf16 = False
        """Run :meth:`_forward_frozen`'s hidden layers in bfloat16 (not saved; meshing sets it
        where the CPU multiplies bfloat16 natively, :func:`bf16_native`)."""

    def forward(self, feats: torch.Tensor, xn: torch.Tensor, x_metric: torch.Tensor,
                center: torch.Tensor, body: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """feats (N, C), xn (N, 3) normalised, x_metric (N, 3) metres, body (N, 7) body features
        [d, n, r] (prior ``body`` only) -> (sdf (N,), albedo (N, 3))."""
        if self.cfg.prior == "body" and body is None:
            raise ValueError("a body-prior field needs body features (Encoding.body)")
        if not torch.is_grad_enabled():
            return self._forward_frozen(feats, xn, x_metric, center, body)
        parts = [feats, positional_encoding(xn, self.cfg.pe_freqs)]
        if self.cfg.prior == "body":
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
            res = bound_residual(res, self.cfg, body[:, 4:7], body[:, 1:4], x_metric)
        else:
            q = (x_metric - center) / self.axes
            prior = (q.norm(dim=-1) - 1.0) * self.axes.min()
        sdf = self.residual_scale * res + prior
        albedo = torch.sigmoid(o[:, 1:])
        return sdf, albedo

    def _forward_frozen(self, feats: torch.Tensor, xn: torch.Tensor, x_metric: torch.Tensor,
                        center: torch.Tensor, body: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward` without autograd (meshing, colour, baking, tracing at inference), the
        same arithmetic in chunks of FROZEN_CHUNK points through buffers kept between calls.

        Why: a 64^3 query batch made every layer allocate and free a (N, width) activation of
        hundreds of MB, which glibc maps and unmaps each time, so every batch faulted its pages
        in again (a third of the meshing time was system time). Here nothing large is allocated
        per batch: the layers write into two (chunk, width) buffers in place, the skip
        connection's concatenation is a buffer whose tail holds f's input, and its 1/sqrt(2) is
        the matmul's alpha. Same outputs as :meth:`forward` to fp32 rounding (tests check)."""
        if self.frozen_bf16 and self.skip_at >= 1 and feats.dtype == torch.float32:
            return self._forward_frozen_bf16(feats, xn, x_metric, center, body)
        N, dt, dev = feats.shape[0], feats.dtype, feats.device
        W = self.cfg.mlp_width
        sdf = feats.new_empty(N)
        albedo = feats.new_empty(N, 3)
        ws = self._workspace(min(N, FROZEN_CHUNK), dt, dev)
        skip_alpha = 1.0 / math.sqrt(2.0)
        for s in range(0, N, FROZEN_CHUNK):
            e = min(s + FROZEN_CHUNK, N)
            n = e - s
            cat = ws["cat"][:n]  # (n, W + in_dim) = [h, h0] of the skip layer
            h0 = cat[:, W:]  # (n, in_dim)
            self._write_inputs(h0, ws, feats[s:e], xn[s:e], None if body is None else body[s:e])
            h, pong = h0, 0
            for i, layer in enumerate(self.layers):
                if i + 1 == self.skip_at:  # the layer before the skip writes straight into cat
                    out = cat[:, :W]
                else:  # alternate: never the buffer holding this layer's input
                    out, pong = ws["ab"][pong, :n], 1 - pong
                if i == self.skip_at:
                    torch.addmm(layer.bias, cat, layer.weight.t(), alpha=skip_alpha, out=out)
                else:
                    torch.addmm(layer.bias, h, layer.weight.t(), out=out)
                F.silu(out, inplace=True)
                h = out
            o = torch.addmm(self.out.bias, h, self.out.weight.t(), out=ws["o"][:n])  # (n, 4)
            self._write_outputs(o, s, e, x_metric, center, body, sdf, albedo)
        return sdf, albedo

    def _write_outputs(self, o: torch.Tensor, s: int, e: int, x_metric: torch.Tensor, center: torch.Tensor,
                       body: torch.Tensor | None, sdf: torch.Tensor, albedo: torch.Tensor) -> None:
        """The last layer's output o (n, 4) float32 of points s:e -> sdf[s:e], albedo[s:e]."""
        res = o[:, 0]
        if self.cfg.prior == "body":
            prior = body[s:e, 0]
            res = bound_residual(res, self.cfg, body[s:e, 4:7], body[s:e, 1:4], x_metric[s:e])
        else:
            q = (x_metric[s:e] - center) / self.axes
            prior = (q.norm(dim=-1) - 1.0) * self.axes.min()
        torch.add(prior, res, alpha=self.residual_scale, out=sdf[s:e])
        torch.sigmoid(o[:, 1:], out=albedo[s:e])

    def _forward_frozen_bf16(self, feats: torch.Tensor, xn: torch.Tensor, x_metric: torch.Tensor,
                             center: torch.Tensor, body: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_forward_frozen` with every product in bfloat16 (oneDNN sums in float32).

        f's input is split into two bfloat16 parts, hi = bf16(x) and lo = bf16(x - hi), read by
        the first and the skip layer with the same weights (W x = W hi + W lo to ~16 bits): the
        input rounded to bfloat16's 8 bits was most of the error (the body distance and the
        Fourier features most). On the shipped network at the example photo's surface (+-3 mm):
        SDF error rms 0.10 mm with the split, 0.14 mm with the input rounded, against 7.8 mm
        voxels at 256^3 (README "Speed" has the mesh-level numbers).

        Why: on a CPU with native bfloat16 products (AVX512-BF16, AMX) this runs 2.2-3x faster
        than :meth:`_forward_frozen` in float32 (2 cores here: 0.50 vs 1.1-1.6 s for 173k points)."""
        N, dev = feats.shape[0], feats.device
        W, D = self.cfg.mlp_width, self.in_dim
        sdf = feats.new_empty(N)
        albedo = feats.new_empty(N, 3)
        n0 = min(N, FROZEN_CHUNK)
        ws = self._workspace(n0, torch.float32, dev)
        wb = self._workspace_bf16(n0, dev)
        layers, out_t, out_b = self._bf16_layers()
        for s in range(0, N, FROZEN_CHUNK):
            e = min(s + FROZEN_CHUNK, N)
            n = e - s
            x32 = ws["cat"][:n, W:]  # (n, D) float32 input
            self._write_inputs(x32, ws, feats[s:e], xn[s:e], None if body is None else body[s:e])
            cat = wb["cat"][:n]  # (n, W + 2D) bfloat16 = [h, hi, lo] of the skip layer
            hi, lo = cat[:, W:W + D], cat[:, W + D:]
            hi.copy_(x32)
            lo.copy_(x32.sub_(hi))
            h, pong = cat[:, W:], 0
            for i, (weight_t, bias) in enumerate(layers):
                if i + 1 == self.skip_at:
                    out = cat[:, :W]
                else:
                    out, pong = wb["ab"][pong, :n], 1 - pong
                torch.addmm(bias, cat if i == self.skip_at else h, weight_t, out=out)
                F.silu(out, inplace=True)
                h = out
            o = torch.addmm(out_b, h, out_t, out=wb["o"][:n]).float()  # (n, 4)
            self._write_outputs(o, s, e, x_metric, center, body, sdf, albedo)
        return sdf, albedo

    def _bf16_layers(self) -> tuple:
        """The layers as :meth:`_forward_frozen_bf16` multiplies them, in bfloat16: ([(weight.t(),
        bias)] of the hidden layers, the first and the skip layer's input columns twice (hi,
        lo), the skip layer scaled by 1/sqrt 2; the output layer's weight.t() and bias). Cached
        while the parameters are unchanged (same storage and autograd version)."""
        params = [p for l in [*self.layers, self.out] for p in (l.weight, l.bias)]
        key = tuple((p.data_ptr(), p._version) for p in params)
        cache = getattr(self, "_bf16", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        W, bf = self.cfg.mlp_width, torch.bfloat16
        with torch.no_grad():
            layers = []
            for i, l in enumerate(self.layers):
                w = l.weight
                if i == 0:
                    w = torch.cat([w, w], 1)
                elif i == self.skip_at:
                    w = torch.cat([w, w[:, W:]], 1) / math.sqrt(2.0)
                layers.append((w.to(bf).t(), l.bias.to(bf)))
            built = (layers, self.out.weight.to(bf).t(), self.out.bias.to(bf))
        self._bf16 = (key, built)
        return built

    def _workspace_bf16(self, n: int, device: torch.device) -> dict[str, torch.Tensor]:
        """bfloat16 buffers of :meth:`_forward_frozen_bf16` (grown, never shrunk)."""
        wb = getattr(self, "_wsb", None)
        if wb is None or wb["ab"].shape[1] < n or wb["ab"].device != device:
            W = self.cfg.mlp_width
            mk = lambda *shape: torch.empty(*shape, dtype=torch.bfloat16, device=device)  # noqa: E731
            wb = {"cat": mk(n, W + 2 * self.in_dim), "ab": mk(2, n, W), "o": mk(n, 4)}
            self._wsb = wb
        return wb

    def _workspace(self, n: int, dtype: torch.dtype, device: torch.device) -> dict[str, torch.Tensor]:
        """Buffers for :meth:`_forward_frozen`, kept between calls (grown, never shrunk)."""
        ws = getattr(self, "_ws", None)
        if ws is not None and ws["cat"].shape[0] >= n and ws["cat"].dtype == dtype and ws["cat"].device == device:
            return ws
        W = self.cfg.mlp_width
        mk = lambda *shape: torch.empty(*shape, dtype=dtype, device=device)  # noqa: E731
        ws = {"cat": mk(n, W + self.in_dim), "ab": mk(2, n, W), "o": mk(n, 4),
              "pe": mk(n, self.cfg.pe_freqs, 3), "bpe": mk(n, self.cfg.body_pe_freqs, 3)}
        self._ws = ws
        return ws

    def _write_inputs(self, h0: torch.Tensor, ws: dict, feats: torch.Tensor, xn: torch.Tensor,
                      body: torch.Tensor | None) -> None:
        """f's input (n, in_dim) = [feats, gamma(xn), body_inputs] written into ``h0`` in place,
        the column order of :meth:`forward`'s concatenation."""
        n, C = feats.shape
        h0[:, :C].copy_(feats)
        k = _write_pe(h0, C, xn, self.cfg.pe_freqs, ws["pe"][:n])
        if body is not None:
            torch.mul(body[:, :1], 10.0, out=h0[:, k:k + 1])
            h0[:, k + 1:k + 4].copy_(body[:, 1:4])
            _write_pe(h0, k + 4, body[:, 4:7], self.cfg.body_pe_freqs, ws["bpe"][:n])
