"""The colour head (ModelConfig.albedo_rgb): grown at zero, read by albedo only, fed by the pixel."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from phorhum_cli import camera
from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.model import fields, phorhum
from phorhum_cli.model.phorhum import build_model, grow_from
from phorhum_cli.render.sphere_trace import RaySdf


def _cfg(**kw) -> ModelConfig:
    return ModelConfig(name="t", image_size=32, enc_channels=(8, 16, 16), dec_channels=(16,), feature_dim=8,
                       mlp_width=32, mlp_depth=4, pe_freqs=3, shading_width=16, shading_depth=2,
                       feature_interp="bspline", **kw)


def _points(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return ((torch.rand(1, n, 3, generator=g) - 0.5) * torch.tensor(camera.BOX_HALF)
            + torch.tensor(camera.BOX_CENTER))  # (1, n, 3)


def _query(m, image, p, grad=False):
    with torch.set_grad_enabled(grad):
        enc = m.encode(image)
        sdf, alb = m.query(enc, p)
    return sdf.detach(), alb.detach()


@pytest.fixture(scope="module")
def pair():
    torch.manual_seed(0)
    old = build_model(_cfg()).eval()
    torch.nn.init.normal_(old.field.out.weight, 0.0, 0.3)
    new = build_model(_cfg(albedo_rgb=16)).eval()
    grown = grow_from(new, old.state_dict())
    return old, new, grown


def test_grown_head_starts_as_the_network_without_it(pair):
    old, new, grown = pair
    assert sorted(grown) == sorted(f"field.colour.{k} (new colour head)"
                                   for k in ("0.weight", "0.bias", "2.weight", "2.bias"))
    img, p = torch.rand(1, 3, 32, 32), _points(500)
    for grad in (False, True):
        s0, a0 = _query(old, img, p, grad)
        s1, a1 = _query(new, img, p, grad)
        assert float((s0 - s1).abs().max()) == 0.0
        assert float((a0 - a1).abs().max()) < 1e-7
        assert float(a0.std()) > 1e-3  # not a comparison of constants


def test_head_changes_albedo_from_the_pixel_never_the_sdf(pair, monkeypatch):
    _, new, _ = pair
    m = build_model(new.cfg).eval()
    m.load_state_dict(new.state_dict())
    torch.manual_seed(3)
    torch.nn.init.normal_(m.field.colour[2].weight, 0.0, 1.0)
    img, p = torch.rand(1, 3, 32, 32), _points(1000)
    s0, a0 = _query(new, img, p)
    s1, a1 = _query(m, img, p)
    assert float((s0 - s1).abs().max()) == 0.0
    assert float((a0 - a1).abs().mean()) > 0.01
    # the image's colour reaches the albedo through the head: a redder image, a different albedo
    red = img.clone()
    red[:, 0] = 1.0
    _, a2 = _query(m, red, p)
    assert float((a2 - a1).abs().mean()) > 0.005
    # the no-grad path (chunked buffers) gives the autograd path's numbers with the head on
    monkeypatch.setattr(fields, "FROZEN_CHUNK", 96)
    monkeypatch.setattr(phorhum, "QUERY_CHUNK", 300)
    s3, a3 = _query(m, img, p, grad=True)
    s4, a4 = _query(m, img, p, grad=False)
    assert float((s3 - s4).abs().max()) < 1e-6 and float((a3 - a4).abs().max()) < 1e-6


def test_ray_sdf_and_errors_with_a_head(pair):
    _, new, _ = pair
    img = torch.rand(1, 3, 32, 32)
    with torch.no_grad():
        enc = new.encode(img)
        dirs = torch.nn.functional.normalize(torch.tensor([[[0.0, 0.0, 1.0], [0.05, 0.1, 1.0]]]), dim=-1)
        pts = dirs[0] * camera.SUBJECT_DISTANCE
        ray = RaySdf(new, enc, dirs)(pts, torch.arange(2))
        direct = new.query(enc, pts[None])[0][0]
    assert float((ray - direct).abs().max()) < 1e-6
    with pytest.raises(ConfigError, match="colour head"):
        new.query(dataclasses.replace(enc, image=None), pts[None])
    # the SDF alone skips the head (meshing, sphere tracing): it needs no image and is the same
    with torch.no_grad():
        alone = new.query_sdf(dataclasses.replace(enc, image=None), pts[None])[0]
    assert float((alone - direct).abs().max()) == 0.0
    with pytest.raises(ConfigError, match="albedo_rgb"):
        _cfg(albedo_rgb=-1)
