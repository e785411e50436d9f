"""Each loss term on inputs with a known answer."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from phorhum_cli.errors import CheckpointError, ConfigError
from phorhum_cli.train import losses as L
from phorhum_cli.train.config import TrainConfig


def test_surface_loss_known_value():
    sdf = torch.tensor([[0.1, -0.2]])
    grad = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 3.0, 4.0]]])
    gt = torch.tensor([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])
    # |d| mean = 0.15; ||n - n_gt|| = 0 and sqrt(9 + 9) = 4.2426
    got = L.surface_loss(sdf, grad, gt, w_g1=2.0, w_g2=0.5)
    assert got.item() == pytest.approx((2 * 0.1 + 0.5 * 0 + 2 * 0.2 + 0.5 * math.sqrt(18)) / 2, rel=1e-6)


def test_sign_loss_target_is_outside_probability():
    k = torch.tensor(10.0)
    sdf = torch.tensor([0.3, -0.3, 0.0])
    inside = torch.tensor([0.0, 1.0, 1.0])
    got = L.sign_loss(sdf, inside, k)
    # -log(sigmoid(3)) twice (both correct) and log(2) for the undecided point
    want = (2 * -math.log(1 / (1 + math.exp(-3))) + math.log(2)) / 3
    assert got.item() == pytest.approx(want, rel=1e-6)
    # wrong labels cost more than right ones
    assert L.sign_loss(sdf[:2], 1 - inside[:2], k) > 1.0 > L.sign_loss(sdf[:2], inside[:2], k)
    # masked: only the first element counts
    assert L.sign_loss(sdf, inside, k, torch.tensor([1.0, 0, 0])).item() == pytest.approx(
        -math.log(1 / (1 + math.exp(-3))), rel=1e-6)


def test_eikonal_loss():
    g = torch.tensor([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0]])
    assert L.eikonal_loss(g).item() == pytest.approx((16 + 0) / 2)


def test_albedo_and_l1_losses():
    a = torch.zeros(1, 2, 3)
    gt = torch.tensor([[[0.3, 0.3, 0.3], [0.6, 0.0, 0.0]]])
    assert L.l1_loss(a, gt).item() == pytest.approx((0.3 + 0.2) / 2)
    assert L.l1_loss(a, gt, torch.tensor([[0.0, 1.0]])).item() == pytest.approx(0.2)
    assert L.l1_loss(a, gt, torch.zeros(1, 2)).item() == 0.0  # empty mask -> 0, not NaN
    got = L.albedo_loss(a, gt, a, gt * 2, 0.5, 0.3)
    assert got.item() == pytest.approx(0.5 * 0.25 + 0.3 * 0.5)


def test_render_albedo_loss_sums_front_and_back():
    a = torch.full((1, 3, 3), 0.5)
    gt_f, gt_b = torch.full((1, 3, 3), 0.7), torch.full((1, 3, 3), 0.1)
    m = torch.tensor([[True, True, False]])
    assert L.render_albedo_loss(a, gt_f, m, a, gt_b, m).item() == pytest.approx(0.2 + 0.4)


def test_shading_loss():
    alb = torch.full((1, 1, 3), 0.5)
    s = torch.full((1, 1, 3), 2.0)
    px = torch.full((1, 1, 3), 0.75)
    assert L.shading_loss(alb, s, px).item() == pytest.approx(0.25)


def test_ssim_identity_and_decrease():
    torch.manual_seed(0)
    x = torch.rand(2, 3, 16, 16)
    assert L.ssim(x, x).item() == pytest.approx(1.0, abs=1e-5)
    assert L.structural_loss(x, x).item() == pytest.approx(0.0, abs=1e-5)
    noisy = (x + 0.3 * torch.randn_like(x)).clamp(0, 1)
    assert 0.1 < L.structural_loss(noisy, x).item() < 1.5
    # differentiable
    y = noisy.clone().requires_grad_(True)
    L.structural_loss(y, x).backward()
    assert y.grad.abs().sum() > 0


def test_vgg_loss_loads_safetensors_and_rejects_others(tmp_path):
    from safetensors.torch import save_file

    # random VGG16 weights in torchvision naming
    torch.manual_seed(0)
    layers, c = [], 3
    for v in L._VGG16[:-1]:
        if v == "M":
            layers.append(torch.nn.MaxPool2d(2))
        else:
            layers += [torch.nn.Conv2d(c, v, 3, padding=1), torch.nn.ReLU()]
            c = v
    feats = torch.nn.Sequential(*layers[:L._VGG_TAPS[-1] + 1])
    path = tmp_path / "vgg16.safetensors"
    save_file({f"features.{k}": v for k, v in feats.state_dict().items()}, str(path))
    vgg = L.VGGLoss(path)
    x = torch.rand(1, 3, 16, 16)
    assert vgg(x, x).item() == 0.0
    assert vgg(x, 1 - x).item() > 0
    with pytest.raises(CheckpointError):
        L.VGGLoss(tmp_path / "vgg16.pth")
    bad = tmp_path / "bad.safetensors"
    save_file({"x": torch.zeros(1)}, str(bad))
    with pytest.raises(CheckpointError):
        L.VGGLoss(bad)


def test_schedules_and_config_validation():
    cfg = TrainConfig.small()
    assert cfg.g1_weight(0) == 1.0
    assert cfg.g1_weight(cfg.g1_ramp_steps // 2) == pytest.approx(8.0)
    assert cfg.g1_weight(10 * cfg.g1_ramp_steps) == 15.0
    assert cfg.lr_at(0) == pytest.approx(1e-4)
    assert cfg.lr_at(50_000) == pytest.approx(0.9e-4)
    warm = dataclasses.replace(cfg, warmup_steps=100)
    assert warm.lr_at(0) == pytest.approx(1e-6)
    assert warm.lr_at(49) == pytest.approx(0.5e-4, rel=1e-3)
    assert warm.lr_at(99) == pytest.approx(cfg.lr_at(99))
    assert warm.lr_at(50_000) == pytest.approx(0.9e-4)
    assert TrainConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ConfigError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(ConfigError, match="amp"):
        TrainConfig(amp="fp8")


def test_matte_image_whitens_background_only():
    import numpy as np

    from phorhum_cli.train.data import matte_image

    img = np.full((4, 4, 3), 7, np.uint8)
    mask = np.zeros((4, 4), np.uint8)
    mask[1:3, 1:3] = 1
    out = matte_image(img, mask)
    assert (out[mask > 0] == 7).all() and (out[mask == 0] == 255).all()
