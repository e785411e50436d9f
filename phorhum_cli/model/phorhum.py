"""PHORHUM: G (U-Net) -> pixel-aligned features -> f (SDF + albedo), s (shading), l (light)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from .. import camera
from ..config import ModelConfig
from .fields import ImplicitField
from .sampling import sample_map
from .shading import IlluminationHead, ShadingNet
from .unet import UNet


QUERY_CHUNK = 32768
"""Points per chunk of a no-grad :meth:`Phorhum.query` (features, body distances, field)."""


@dataclass
class Encoding:
    """What the image encoder gives back: everything the point queries need."""

    features: torch.Tensor
    """(B, C, h, w) pixel-aligned feature map, channels-last in memory (faster grid_sample)."""
    code: torch.Tensor
    """(B, illum_dim) illumination code l."""
    body: list | None = None
    """Per image, the fitted body as a :class:`phorhum_cli.body.field.BodySDF` (prior ``body``)."""


class Phorhum(nn.Module):
    """The whole network. Points are in the camera frame of :mod:`phorhum_cli.camera` (metres)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.unet = UNet(cfg)
        self.field = ImplicitField(cfg)
        self.shading = ShadingNet(cfg)
        self.illum = IlluminationHead(self.unet.bottleneck_channels, cfg)
        self.blend_evaluations = 0
        """Points f was evaluated at a second time for ``cfg.body_blend`` (a counter for the
        benchmarks: each is one more pass through f's MLP; not saved)."""
        # Learnable sharpness k of sigma(k d), used by the sign loss and the ray sign test.
        self.sharpness = nn.Parameter(torch.tensor(float(cfg.init_sharpness)))
        self.register_buffer("center", torch.tensor(camera.BOX_CENTER), persistent=False)

    # ---------------------------------------------------------------------------- encoding
    def encode(self, image: torch.Tensor) -> Encoding:
        """image (B, 3, H, W) float in [0, 1] -> Encoding. H = W = cfg.image_size."""
        feats, bottleneck = self.unet(image)
        return Encoding(feats.contiguous(memory_format=torch.channels_last), self.illum(bottleneck))

    def sample_features(self, enc: Encoding, points: torch.Tensor) -> torch.Tensor:
        """Pixel access b(G(I), pi(x)): points (B, N, 3) -> features (B, N, C).

        ``cfg.feature_interp`` picks b (:mod:`.sampling`): bilinear (the paper) or a cubic,
        whose derivative is continuous across texels, so the SDF's gradient (the normals) is too.
        """
        uv = camera.project(points)  # (B, N, 2)
        return sample_map(enc.features, uv, self.cfg.feature_interp, self.training and torch.is_grad_enabled())  # (B, N, C)

    # ------------------------------------------------------------------------------ fields
    def query(self, enc: Encoding, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """points (B, N, 3) -> (sdf (B, N), albedo (B, N, 3))."""
        B, N, _ = points.shape
        if N > QUERY_CHUNK and not torch.is_grad_enabled():
            # Inference: chunks, so the features and body queries of a 64^3 batch never
            # allocate (and fault in) hundreds of MB at once; the field reuses its buffers.
            sdf, albedo = points.new_empty(B, N), points.new_empty(B, N, 3)
            for s in range(0, N, QUERY_CHUNK):
                sdf[:, s:s + QUERY_CHUNK], albedo[:, s:s + QUERY_CHUNK] = self._query(enc, points[:, s:s + QUERY_CHUNK])
            return sdf, albedo
        return self._query(enc, points)

    def _query(self, enc: Encoding, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        B, N, _ = points.shape
        z = self.sample_features(enc, points).reshape(B * N, -1)  # (BN, C)
        x = points.reshape(B * N, 3)
        body = None
        if self.cfg.prior == "body":
            if enc.body is None or len(enc.body) != B:
                from ..errors import ConfigError

                raise ConfigError("this network reconstructs around a fitted body (prior 'body'): "
                                  "give it one (phorhum reconstruct fits it; Encoding.body)")
            if self.cfg.body_blend > 0 and self.field.residual_scale != 0:  # (the body alone needs no blend)
                return self._query_blended(enc, points, z, x)
            body = torch.cat([enc.body[b].features(points[b]) for b in range(B)])  # (BN, 7)
        sdf, albedo = self.field(z, camera.normalise_points(x), x, self.center, body)
        return sdf.view(B, N), albedo.view(B, N, 3)

    def _query_blended(self, enc: Encoding, points: torch.Tensor, z: torch.Tensor, x: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`_query` with ``cfg.body_blend``: f evaluated a second time, with the features of
        the second-nearest body part, wherever that part is nearly as near, and blended with
        weight 0.5 (1 - smoothstep(t / body_blend)), t the difference of the two distances: 0.5
        where they are equal, so the blend is the same seen from either part, and 0 from t =
        body_blend on. z (BN, C), x (BN, 3) -> sdf (B, N), albedo (B, N, 3)."""
        B, N, _ = points.shape
        tau = float(self.cfg.body_blend)
        feats, others, index = [], [], []
        for b in range(B):
            f, o, i = enc.body[b].features_pair(points[b], tau)
            feats.append(f)
            if o is not None:
                others.append(o)
                index.append(i + b * N)
        body = torch.cat(feats)
        xn = camera.normalise_points(x)
        sdf, albedo = self.field(z, xn, x, self.center, body)
        if not others:
            return sdf.view(B, N), albedo.view(B, N, 3)
        other, idx = torch.cat(others), torch.cat(index)
        self.blend_evaluations += len(idx)
        sdf_o, alb_o = self.field(z[idx], xn[idx], x[idx], self.center, other)
        t = ((other[:, 0].abs() - body[idx, 0].abs()) / tau).clamp(0.0, 1.0)
        # the weight is held fixed in the gradient: the normal is the blend of the two fields'
        # normals, not tilted by how fast the weight changes where the two disagree
        w = (0.5 * (1.0 - t * t * (3.0 - 2.0 * t))).detach()  # (M,)
        blended = (1.0 - w) * sdf[idx] + w * sdf_o
        sdf = sdf.index_put((idx,), blended.to(sdf.dtype))
        albedo = albedo.index_put((idx,), ((1.0 - w[:, None]) * albedo[idx] + w[:, None] * alb_o).to(albedo.dtype))
        return sdf.view(B, N), albedo.view(B, N, 3)

    def query_sdf(self, enc: Encoding, points: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3) -> sdf (B, N)."""
        return self.query(enc, points)[0]

    def query_with_normals(self, enc: Encoding, points: torch.Tensor, create_graph: bool = False
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """points (B, N, 3) -> (sdf (B, N), albedo (B, N, 3), grad (B, N, 3) = n_x = nabla_x d).

        With ``create_graph`` the gradient is differentiable (training: eikonal, normal loss).
        """
        with torch.enable_grad():
            p = points if points.requires_grad else points.detach().requires_grad_(True)
            sdf, albedo = self.query(enc, p)
            (grad,) = torch.autograd.grad(sdf.sum(), p, create_graph=create_graph)
        return sdf, albedo, grad

    def shade(self, normals: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """s(n, l): normals (B, N, 3) (normalised inside), code (B, L) -> shading (B, N, 3)."""
        B, N, _ = normals.shape
        n = F.normalize(normals, dim=-1).reshape(B * N, 3)
        l = code[:, None, :].expand(B, N, code.shape[-1]).reshape(B * N, -1)
        return self.shading(n, l).view(B, N, 3)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def build_model(cfg: ModelConfig) -> Phorhum:
    """A freshly initialised network for ``cfg``."""
    return Phorhum(cfg)


def with_feature_interp(model: Phorhum, mode: str) -> Phorhum:
    """``model`` itself, now sampling its features with ``mode`` (see ``FEATURE_INTERPS``).

    Both modes read the same feature map with the same parameters, so a checkpoint trained
    with one can be evaluated with the other. Raises ConfigError for an unknown mode.
    """
    cfg = dataclasses.replace(model.cfg, feature_interp=mode)  # validates the mode
    model.cfg = cfg
    model.field.cfg = cfg
    return model


def grow_from(model: Phorhum, state: dict[str, torch.Tensor]) -> list[str]:
    """Load ``state`` (a checkpoint of a network that differs from ``model`` only in f's input
    width, e.g. an ellipsoid-prior ``small`` into ``small-body``) into ``model``.

    Tensors of equal shape are copied; a linear layer whose input grew keeps the old columns
    (new inputs are appended last) and gets zero weights on the new ones, so at the first step
    f computes exactly what the old network did, now as a residual to the new prior.
    Returns the names of the grown tensors; raises ConfigError for anything else.
    """
    from ..errors import ConfigError

    own = model.state_dict()
    grown = []
    with torch.no_grad():
        for k, v in own.items():
            if k not in state:
                raise ConfigError(f"--init: the checkpoint has no tensor {k!r}; it is not a smaller twin of this network")
            w = state[k].to(v.dtype)
            if w.shape == v.shape:
                v.copy_(w)
            elif w.ndim == 2 and v.ndim == 2 and w.shape[0] == v.shape[0] and w.shape[1] < v.shape[1]:
                v.zero_()
                v[:, :w.shape[1]] = w
                grown.append(k)
            else:
                raise ConfigError(f"--init: tensor {k!r} has shape {tuple(w.shape)} in the checkpoint but "
                                  f"{tuple(v.shape)} here; only f's input may grow")
        if grown and model.cfg.prior == "body":
            # The old SDF output was a residual to another prior: start the new one at zero
            # (the field is then exactly the body's SDF), keep the albedo head and every
            # hidden layer, which hold what the old network learnt from images.
            nn.init.normal_(model.field.out.weight[:1], 0.0, 1e-3)
            model.field.out.bias[:1].zero_()
            grown.append("field.out (SDF row reset)")
    return grown
