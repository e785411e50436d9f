"""Body-conditioned field (ModelConfig.prior = 'body'): d_body + f, on an analytic sphere 'body'."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from phorhum_cli import camera
from phorhum_cli.body.field import BodySDF
from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.model.phorhum import build_model, grow_from

R = 0.4
CENTRE = np.array(camera.BOX_CENTER)


@pytest.fixture(scope="module")
def sphere_body() -> BodySDF:
    s = trimesh.creation.icosphere(subdivisions=4, radius=R)
    return BodySDF(s.vertices + CENTRE, s.faces, canonical=s.vertices, max_dist=0.3)


def _pts(n=400, seed=0):
    g = np.random.default_rng(seed)
    d = g.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = g.uniform(0.2, 0.6, (n, 1))
    return torch.tensor(CENTRE + d * r, dtype=torch.float32)


def test_body_features_are_a_sphere_sdf(sphere_body):
    p = _pts().requires_grad_(True)
    f = sphere_body.features(p)
    true = (p - torch.tensor(CENTRE, dtype=torch.float32)).norm(dim=1) - R
    assert float((f[:, 0] - true).abs().max()) < 2e-3  # icosphere facets: < 2 mm from the sphere
    (g,) = torch.autograd.grad(f[:, 0].sum(), p)
    radial = (p - torch.tensor(CENTRE, dtype=torch.float32)) / (p - torch.tensor(CENTRE, dtype=torch.float32)).norm(dim=1, keepdim=True)
    assert float((g * radial).sum(1).min()) > 0.99  # the distance gradient points outward
    assert float((f[:, 1:4] * radial).sum(1).min()) > 0.98  # body normal at the nearest point
    far = torch.tensor(CENTRE + [[0.0, 0.0, 0.9]], dtype=torch.float32)
    assert float(sphere_body.features(far)[0, 0]) == pytest.approx(0.3)  # clamped, outside


def test_rest_coordinates_of_the_nearest_body_point_and_nan_out_of_reach(sphere_body):
    """The photo albedo's colour match reads the body's rest pose at each surface point: here the
    sphere's own coordinates (canonical = centred vertices), radially projected onto it."""
    g = np.random.default_rng(1)
    d = g.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    near = CENTRE + d * g.uniform(0.3, 0.5, (300, 1))
    rest = sphere_body.rest_coordinates(near)
    assert rest.shape == (300, 3) and rest.dtype == np.float32
    assert np.abs(rest - d * R).max() < 5e-3  # the nearest point's rest coordinates, within a facet
    far = sphere_body.rest_coordinates(CENTRE + np.array([[0.0, 0.0, 0.9], [0.0, 0.75, 0.0]]))
    assert np.isnan(far).all()  # beyond max_dist: no body point, no coordinates


def test_ellipsoid_checkpoint_grows_into_body_prior(sphere_body):
    """--init from a body-free network: its albedo is kept exactly, its SDF starts as d_body."""
    torch.manual_seed(0)
    old = build_model(ModelConfig.tiny())
    new = build_model(dataclasses.replace(ModelConfig.tiny(), prior="body"))
    grown = grow_from(new, old.state_dict())
    assert "field.layers.0.weight" in grown
    img = torch.rand(1, 3, 32, 32)
    e_old, e_new = old.encode(img), new.encode(img)
    e_new.body = [sphere_body]
    p = _pts(200)[None]
    _, a_old = old.query(e_old, p)
    d_new, a_new = new.query(e_new, p)
    assert float((a_old - a_new).abs().max()) < 1e-5
    d_body = sphere_body.features(p[0])[:, 0]
    assert float((d_new[0] - d_body).abs().max()) < 0.01  # the reset SDF head adds ~1e-3 noise


def test_body_prior_needs_a_body():
    m = build_model(dataclasses.replace(ModelConfig.tiny(), prior="body"))
    enc = m.encode(torch.rand(1, 3, 32, 32))
    with pytest.raises(ConfigError, match="fitted body"):
        m.query(enc, _pts(3)[None])
    with pytest.raises(ConfigError):
        ModelConfig(prior="capsule")


def test_body_prior_checkpoint_round_trip(tmp_path):
    from phorhum_cli.io.checkpoints import load_model, save_model

    cfg = ModelConfig.small_body()
    assert cfg.prior == "body" and cfg.name == "small-body"
    tiny = dataclasses.replace(ModelConfig.tiny(), prior="body")
    save_model(build_model(tiny), tmp_path / "b.safetensors")
    assert load_model(tmp_path / "b.safetensors").cfg == tiny


def test_carve_bound_limits_only_carving():
    """body_carve bounds f where it removes body (f > 0) and leaves growth (f < 0) at
    body_residual; both branches have slope 1 at 0 (C1), and 0 keeps the symmetric bound."""
    from phorhum_cli.model.fields import bound_residual

    f = torch.linspace(-1.0, 1.0, 2001, dtype=torch.float64)
    sym = bound_residual(f, ModelConfig.small_body())
    assert torch.allclose(sym, 0.2 * torch.tanh(f / 0.2))
    cfg = dataclasses.replace(ModelConfig.small_body(), body_carve=0.03)
    b = bound_residual(f, cfg)
    assert 0.0299 < float(b.max()) <= 0.03  # carving saturates at 3 cm
    assert float(b.min()) < -0.199  # growth keeps its 20 cm
    assert torch.equal(b[f <= 0], sym[f <= 0])
    small = f.abs() < 1e-3
    assert float((b[small] - f[small]).abs().max()) < 1e-6  # ~identity near 0: f^3 / (3 c^2) = 3.7e-7 m at 1 mm
    g = torch.diff(b) / torch.diff(f)
    assert float(g.max()) <= 1.0 + 1e-6 and float((g[999] - g[1000]).abs()) < 1e-3  # no kink at 0


def test_arm_bound_caps_growth_on_the_arms_only():
    """body_residual_arms: growth saturates at that bound where the nearest body point is on an
    arm (rest-pose |x| beyond the shoulders, above the hips), keeps body_residual on the torso
    and legs, and leaves carving and small residuals as they were."""
    from phorhum_cli.model.fields import arm_weight, bound_residual

    rest = torch.tensor([[0.45, 0.0, 0.10],    # hand (A-pose: hanging beside the hips, above z = 0.05)
                         [-0.30, 0.02, 0.35],  # right upper arm
                         [0.08, 0.10, 0.20],   # chest
                         [0.20, 0.0, -0.60],   # outer shin (as wide as an arm's |x|, but below the hips)
                         [0.0, 0.0, 0.70]],    # head
                        dtype=torch.float64)
    assert arm_weight(rest).tolist() == [1.0, 1.0, 0.0, 0.0, 0.0]
    cfg = dataclasses.replace(ModelConfig.small_body(), body_carve=0.025, body_residual_arms=0.08)
    big = torch.full((5,), -1.0, dtype=torch.float64)  # f asks for 1 m of growth everywhere
    grown = bound_residual(big, cfg, rest)
    assert torch.allclose(grown[:2], torch.full((2,), -0.08 * np.tanh(1 / 0.08), dtype=torch.float64))
    assert torch.allclose(grown[2:], torch.full((3,), -0.2 * np.tanh(1 / 0.2), dtype=torch.float64))
    carve = bound_residual(-big, cfg, rest)
    assert torch.allclose(carve, torch.full((5,), 0.025 * np.tanh(1 / 0.025), dtype=torch.float64))
    small = torch.full((5,), -1e-3, dtype=torch.float64)
    assert float((bound_residual(small, cfg, rest) - small).abs().max()) < 1e-6
    # without rest-pose coordinates, or with the default 0, the bound is body_residual's
    assert torch.equal(bound_residual(big, cfg), bound_residual(big, dataclasses.replace(cfg, body_residual_arms=0.0), rest))
    with pytest.raises(ConfigError, match="body_residual_arms"):
        dataclasses.replace(cfg, body_residual_arms=0.3)


def test_arm_weight_separates_annys_arms_from_its_body():
    """On Anny's rest-pose mean body (the frame of the body features' rest coordinates), the
    vertices its arm bones carry get arm weight 1 and the rest 0, but for a band at the shoulder."""
    from phorhum_cli.body.field import canonical_coordinates
    from phorhum_cli.body.model import get_body
    from phorhum_cli.model.fields import arm_weight

    body = get_body("cpu")
    rest = torch.as_tensor(canonical_coordinates(body), dtype=torch.float64)
    arm_bones = [i for i, name in enumerate(body.bone_labels)
                 if any(k in name for k in ("upperarm", "lowerarm", "wrist", "finger", "metacarpal", "hand"))]
    weights = torch.as_tensor(np.asarray(body.lbs_dense), dtype=torch.float64)
    on_arm = weights[:, arm_bones].sum(1).numpy() > 0.5
    w = arm_weight(rest).numpy()
    below_elbow = on_arm & (rest[:, 2].numpy() < 0.3)  # forearms and hands
    assert float(w[below_elbow].min()) > 0.99
    assert float(np.median(w[on_arm])) == 1.0
    assert float(w[~on_arm].max()) < 0.5 and float((w[~on_arm] > 0).mean()) < 0.05


def test_arm_bound_back_only_caps_growth_behind_the_arms():
    """body_residual_arms_back: the arms' bound holds where the nearest arm point faces away from
    the camera (a fin behind the forearm), not where it faces the camera or is seen edge-on (a hand
    reaching forward, a camera held beside the face), and never off the arms."""
    from phorhum_cli.model.fields import back_weight, bound_residual

    hand = [0.45, 0.0, 0.10]
    rest = torch.tensor([hand, hand, hand, [0.08, 0.10, 0.20]], dtype=torch.float64)  # 3 on the hand, chest
    normal = torch.tensor([[0.0, 0.0, 1.0],   # faces away from the camera (which looks down +z)
                           [0.0, 0.0, -1.0],  # faces the camera
                           [1.0, 0.0, 0.0],   # edge-on, seen from the side of the hand
                           [0.0, 0.0, 1.0]], dtype=torch.float64)  # the chest's back
    x = torch.tensor([[0.0, 0.0, 2.8]] * 4, dtype=torch.float64)
    assert back_weight(normal, x).tolist() == [1.0, 0.0, 0.0, 1.0]
    cfg = dataclasses.replace(ModelConfig.small_body(), body_carve=0.025, body_residual_arms=0.08,
                              body_residual_arms_back=True)
    big = torch.full((4,), -1.0, dtype=torch.float64)
    grown = bound_residual(big, cfg, rest, normal, x)
    arm, full = -0.08 * np.tanh(1 / 0.08), -0.2 * np.tanh(1 / 0.2)
    assert torch.allclose(grown, torch.tensor([arm, full, full, full], dtype=torch.float64))
    # without normals the bound is the all-round arms' bound; without the switch too
    all_round = bound_residual(big, dataclasses.replace(cfg, body_residual_arms_back=False), rest, normal, x)
    assert torch.equal(bound_residual(big, cfg, rest), all_round)
    assert torch.allclose(all_round[:3], torch.full((3,), arm, dtype=torch.float64))
