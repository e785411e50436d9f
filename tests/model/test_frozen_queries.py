"""Inference queries (no autograd) run through reused buffers and give the training path's numbers."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from phorhum_cli import camera
from phorhum_cli.body.field import BodySDF
from phorhum_cli.config import ModelConfig
from phorhum_cli.model import fields, phorhum
from phorhum_cli.model.phorhum import build_model

CENTRE = np.array(camera.BOX_CENTER)


@pytest.fixture(scope="module")
def sphere_body() -> BodySDF:
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    return BodySDF(s.vertices + CENTRE, s.faces, canonical=s.vertices, max_dist=0.3)


def _points(n: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return ((torch.rand(1, n, 3, generator=g) - 0.5) * torch.tensor(camera.BOX_HALF)
            + torch.tensor(camera.BOX_CENTER))  # (1, n, 3)


@pytest.mark.parametrize("prior", ["ellipsoid", "body"])
def test_no_grad_query_equals_the_autograd_path_across_chunks(prior, sphere_body, monkeypatch):
    # small chunks, so that 1,000 points cross several field and query chunk boundaries
    monkeypatch.setattr(fields, "FROZEN_CHUNK", 96)
    monkeypatch.setattr(phorhum, "QUERY_CHUNK", 300)
    torch.manual_seed(0)
    cfg = ModelConfig(name="t", image_size=32, enc_channels=(8, 16, 16), dec_channels=(16,), feature_dim=8,
                      mlp_width=32, mlp_depth=4, pe_freqs=3, shading_width=16, shading_depth=2, prior=prior,
                      feature_interp="bspline")
    m = build_model(cfg).eval()
    torch.nn.init.normal_(m.field.out.weight, 0.0, 0.3)  # a residual that matters
    enc = m.encode(torch.rand(1, 3, 32, 32))
    enc.features = enc.features.detach()
    enc.body = [sphere_body] if prior == "body" else None
    p = _points(1000)
    with torch.enable_grad():
        sdf_ref, alb_ref = (t.detach() for t in m.query(enc, p))
    with torch.no_grad():
        sdf, alb = m.query(enc, p)
        sdf2, _ = m.query(enc, p[:, :50])  # a smaller call after a larger one reuses the buffers
    assert sdf.shape == (1, 1000) and alb.shape == (1, 1000, 3)
    assert float((sdf - sdf_ref).abs().max()) < 1e-6
    assert float((alb - alb_ref).abs().max()) < 1e-6
    assert float((sdf2 - sdf_ref[:, :50]).abs().max()) < 1e-6
    assert float(sdf_ref.std()) > 1e-3  # the comparison is not between constants


def test_no_grad_query_in_float64():
    cfg = ModelConfig.tiny()
    torch.manual_seed(1)
    m = build_model(cfg).double().eval()
    enc = m.encode(torch.rand(1, 3, cfg.image_size, cfg.image_size, dtype=torch.float64))
    p = _points(20).double()
    with torch.enable_grad():
        ref = m.query_sdf(enc, p).detach()
    with torch.no_grad():
        out = m.query_sdf(enc, p)
    assert out.dtype == torch.float64
    assert float((out - ref).abs().max()) < 1e-12


def test_body_closest_point_attributes_are_interpolated_on_its_face(sphere_body):
    """The kernel interpolates position, normal and rest-pose coordinates at the closest point:
    on the icosphere (radius 0.4, canonical = vertices - centre) the point lies on its face (the
    facets are within 0.4 (1 - cos 5.5 deg) = 2 mm of the sphere), the normal points radially
    (within 6 deg), the canonical coordinate is the point minus the centre; beyond max_dist
    (0.3 m) a point keeps its own position, a zero normal and zero coordinates."""
    rng = np.random.default_rng(3)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = rng.uniform(0.15, 0.65, 2000)
    p = (CENTRE + d * r[:, None]).astype(np.float32)
    far = (CENTRE + np.array([[0.0, 0.0, 0.75]])).astype(np.float32)  # 0.35 m from the surface
    c, n, can, s, hit = sphere_body.closest(np.concatenate([p, far]))
    assert hit[:-1].all() and not hit[-1]
    rc = np.linalg.norm(c[:-1] - CENTRE, axis=1)
    assert np.abs(rc - 0.4).max() < 2.5e-3
    assert (np.sign(r - np.linalg.norm(c[:-1] - CENTRE, axis=1)) == s[:-1]).mean() > 0.99
    radial = (c[:-1] - CENTRE) / rc[:, None]
    assert np.abs(np.linalg.norm(n[:-1], axis=1) - 1).max() < 1e-5
    assert (n[:-1] * radial).sum(1).min() > np.cos(np.radians(6))
    assert np.abs(can[:-1] - (c[:-1] - CENTRE)).max() < 1e-5
    assert np.allclose(c[-1], far[0]) and not n[-1].any() and not can[-1].any() and s[-1] == 1.0


def test_body_closest_points_split_over_threads_are_the_same(sphere_body, monkeypatch):
    from phorhum_cli.body import field

    p = _points(3000, seed=2)[0].numpy()
    monkeypatch.setattr(field, "PARALLEL_MIN_POINTS", 10 ** 9)
    one = sphere_body.closest(p)
    monkeypatch.setattr(field, "PARALLEL_MIN_POINTS", 500)
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        three = sphere_body.closest(p)
    finally:
        torch.set_num_threads(torch_threads)
    for a, b in zip(one, three):
        assert np.array_equal(a, b)
    d = sphere_body.distance(p)
    ref = np.linalg.norm(p - CENTRE, axis=1) - 0.4
    near = np.abs(ref) < 0.25
    assert np.abs(d[near] - ref[near]).max() < 5e-3  # icosphere facets
    assert np.all(d[~near & (ref > 0)] >= 0.24)


@pytest.mark.parametrize("prior", ["ellipsoid", "body"])
def test_bf16_meshing_path_is_close_to_float32_and_its_input_split_matters(prior, sphere_body, monkeypatch):
    """The bfloat16 frozen path (meshing): within 1 % of the SDF's spread of the float32 path,
    and its hi/lo input split at most 60 % of the error of the same network run in plain bfloat16."""
    import copy

    monkeypatch.setattr(fields, "FROZEN_CHUNK", 96)  # 1,000 points cross chunk boundaries
    torch.manual_seed(3)
    cfg = ModelConfig(name="t", image_size=32, enc_channels=(8, 16, 16), dec_channels=(16,), feature_dim=8,
                      mlp_width=64, mlp_depth=4, pe_freqs=4, shading_width=16, shading_depth=2, prior=prior,
                      feature_interp="bspline")
    m = build_model(cfg).eval()
    torch.nn.init.normal_(m.field.out.weight, 0.0, 0.3)
    enc = m.encode(torch.rand(1, 3, 32, 32))
    enc.features = enc.features.detach()
    enc.body = [sphere_body] if prior == "body" else None
    p = _points(1000, seed=4)
    with torch.no_grad():
        ref, alb_ref = m.query(enc, p)
        m.field.frozen_bf16 = True
        sdf, alb = m.query(enc, p)
        sdf2, _ = m.query(enc, p[:, :50])  # buffers reused by a smaller call
        m.field.frozen_bf16 = False
        again = m.query_sdf(enc, p)
        # the same residual with every tensor in bfloat16 (the autograd path's arithmetic)
        plain = copy.deepcopy(m.field).to(torch.bfloat16)
        z = m.sample_features(enc, p)[0]
        x = p[0]
        bfeat = sphere_body.features(x) if prior == "body" else None
        with torch.enable_grad():  # the autograd forward (no frozen path)
            sdf_plain, _ = plain(z.bfloat16(), camera.normalise_points(x).bfloat16(), x.bfloat16(),
                                 m.center.bfloat16(), None if bfeat is None else bfeat.bfloat16())
    spread = float(ref.std())
    err = float((sdf - ref).abs().max())
    err_plain = float((sdf_plain.float().detach() - ref[0]).pow(2).mean().sqrt())
    err_rms = float((sdf - ref).pow(2).mean().sqrt())
    assert spread > 1e-2
    assert 0.0 < err < 0.01 * spread, (err, spread)
    assert float((alb - alb_ref).abs().max()) < 0.01
    assert float((sdf2 - sdf[:, :50]).abs().max()) < 1e-6
    assert err_rms < 0.6 * err_plain, (err_rms, err_plain)
    assert torch.equal(again, ref)  # switched back, float32 again


def test_bf16_native_is_a_bool():
    assert isinstance(fields.bf16_native(), bool)
