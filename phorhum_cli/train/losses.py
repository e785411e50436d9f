"""PHORHUM's training losses (paper §3.2), each a pure function of tensors.

Conventions: the SDF d is positive outside, so the "outside" probability is sigma(k d) and the
BCE target of a point is (1 - inside). Masks are float/bool tensors broadcastable to the
per-element loss; a masked mean over an empty mask is 0 (with gradient), never NaN.
"""
from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..errors import CheckpointError


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of ``x`` over elements where ``mask`` (broadcast to x) is set; 0 if none are."""
    if mask is None:
        return x.mean()
    m = mask.to(x.dtype).expand_as(x)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def surface_loss(sdf: torch.Tensor, grad: torch.Tensor, gt_normals: torch.Tensor,
                 w_g1: float, w_g2: float) -> torch.Tensor:
    """L_g = mean(w_g1 |d| + w_g2 ||n - n_gt||) on surface samples.

    sdf (B, N), grad (B, N, 3) = nabla d, gt_normals (B, N, 3) unit.
    """
    return (w_g1 * sdf.abs() + w_g2 * (grad - gt_normals).norm(dim=-1)).mean()


def sign_loss(sdf: torch.Tensor, inside: torch.Tensor, k: torch.Tensor,
              mask: torch.Tensor | None = None) -> torch.Tensor:
    """L_l = BCE(1 - inside, sigma(k d)), computed from logits for stability.

    sdf (...), inside (...) in {0, 1}, k scalar sharpness. Also serves the ray sign test with
    d = min_t d(o + t r) and inside = mask.
    """
    target = 1.0 - inside.to(sdf.dtype)
    bce = F.binary_cross_entropy_with_logits(k * sdf, target, reduction="none")
    return masked_mean(bce, mask)


def eikonal_loss(grad: torch.Tensor) -> torch.Tensor:
    """L_e = mean((||nabla d|| - 1)^2). grad (..., 3)."""
    return ((grad.norm(dim=-1) - 1.0) ** 2).mean()


def l1_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean absolute error over channels and the masked elements.

    pred, target (..., C); mask (...) selects elements (all channels of an element together).
    """
    err = (pred - target).abs().mean(dim=-1)
    return masked_mean(err, mask)


def albedo_loss(a_surface: torch.Tensor, gt_surface: torch.Tensor, a_near: torch.Tensor,
                gt_near: torch.Tensor, w_a1: float, w_a2: float) -> torch.Tensor:
    """L_a = w_a1 L1(surface albedo) + w_a2 L1(near albedo). All (B, N, 3) in [0, 1]."""
    return w_a1 * l1_loss(a_surface, gt_surface) + w_a2 * l1_loss(a_near, gt_near)


def render_albedo_loss(a_front: torch.Tensor, gt_front: torch.Tensor, m_front: torch.Tensor,
                       a_back: torch.Tensor, gt_back: torch.Tensor, m_back: torch.Tensor) -> torch.Tensor:
    """L_r = L1 at front hits vs albedo_front + L1 at back hits vs albedo_back.

    a_*, gt_* (B, R, 3); m_* (B, R) rays in R_G that converged on that side.
    """
    return l1_loss(a_front, gt_front, m_front) + l1_loss(a_back, gt_back, m_back)


def shading_loss(albedo: torch.Tensor, shading: torch.Tensor, pixels: torch.Tensor,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """L1 of albedo o shading vs the image pixel (L_c with traced hits, L_s with GT inputs).

    albedo, shading, pixels (B, N, 3); mask (B, N).
    """
    return l1_loss(albedo * shading, pixels, mask)


def _gaussian_window(size: int, sigma: float, device, dtype) -> torch.Tensor:
    x = torch.arange(size, device=device, dtype=dtype) - (size - 1) / 2
    g = torch.exp(-(x ** 2) / (2 * sigma ** 2))
    g = g / g.sum()
    return g[:, None] * g[None, :]  # (size, size)


def ssim(x: torch.Tensor, y: torch.Tensor, window: int = 7, sigma: float = 1.5) -> torch.Tensor:
    """Mean structural similarity (Wang et al. 2004) of images x, y (N, C, H, W) in [0, 1].

    Gaussian window, 'same' zero padding-free (reflect) filtering; differentiable.
    """
    C = x.shape[1]
    window = min(window, x.shape[-1], x.shape[-2])
    if window % 2 == 0:
        window -= 1
    w = _gaussian_window(window, sigma, x.device, x.dtype)[None, None].expand(C, 1, window, window)
    pad = window // 2

    def filt(t: torch.Tensor) -> torch.Tensor:
        return F.conv2d(F.pad(t, (pad, pad, pad, pad), mode="reflect"), w, groups=C)

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mx, my = filt(x), filt(y)
    sxx = filt(x * x) - mx * mx
    syy = filt(y * y) - my * my
    sxy = filt(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return s.mean()


def structural_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Weight-free stand-in for L_VGG: 1 - SSIM of patches (N, 3, P, P) in [0, 1]."""
    return 1.0 - ssim(pred, target)


# VGG16 conv layout (torchvision's ``vgg16().features``): numbers are output channels, M = pool.
_VGG16 = [64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M"]
_VGG_TAPS = (3, 8, 15, 22)  # relu1_2, relu2_2, relu3_3, relu4_3


class VGGLoss(nn.Module):
    """Perceptual loss (Chen & Koltun 2017 style): mean L1 between VGG16 activations.

    Weights come from a user-supplied safetensors file with torchvision's key names
    (``features.0.weight`` ... or without the ``features.`` prefix). Frozen.
    """

    def __init__(self, weights: Path) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c = 3
        for v in _VGG16[:-1]:
            if v == "M":
                layers.append(nn.MaxPool2d(2))
            else:
                layers += [nn.Conv2d(c, v, 3, padding=1), nn.ReLU(inplace=False)]
                c = v
        self.features = nn.Sequential(*layers[:_VGG_TAPS[-1] + 1])
        self._load(Path(weights))
        self.requires_grad_(False)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1), persistent=False)

    def _load(self, path: Path) -> None:
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        if path.suffix != ".safetensors" or not path.is_file():
            raise CheckpointError(f"--vgg-weights {path}: pass an existing .safetensors file with VGG16 "
                                  "weights (convert a torchvision vgg16 state dict with safetensors)")
        try:
            raw = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise CheckpointError(f"--vgg-weights {path} cannot be read ({exc})") from None
        state = {}
        for k, v in raw.items():
            k = k[len("features."):] if k.startswith("features.") else k
            state[k] = v.float()
        own = self.features.state_dict()
        missing = [k for k in own if k not in state or state[k].shape != own[k].shape]
        if missing:
            raise CheckpointError(f"--vgg-weights {path} is not a VGG16 feature extractor "
                                  f"(e.g. {missing[0]} missing or mis-shaped)")
        self.features.load_state_dict({k: state[k] for k in own})

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """pred, target (N, 3, P, P) in [0, 1] -> scalar."""
        x = (pred - self.mean) / self.std
        y = (target - self.mean) / self.std
        loss = pred.new_zeros(())
        for i, layer in enumerate(self.features):
            x, y = layer(x), layer(y)
            if i in _VGG_TAPS:
                loss = loss + (x - y).abs().mean()
        return loss / len(_VGG_TAPS)
