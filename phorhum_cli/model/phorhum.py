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
            body = torch.cat([enc.body[b].features(points[b]) for b in range(B)])  # (BN, 7)
        sdf, albedo = self.field(z, camera.normalise_points(x), x, self.center, body)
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
