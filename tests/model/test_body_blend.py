"""ModelConfig.body_blend: f blended across the jump of the nearest body point between two parts.

The 'body' is two spheres side by side, each a part of its own (BodySDF.set_parts). Between them
the nearest body point jumps from one sphere to the other on the mid-plane x = 0, and so do the
body features f reads (the nearest point's normal and rest-pose coordinates): a network whose
output depends on them jumps there too, which marching cubes turns into a toothed crease.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from phorhum_cli import camera
from phorhum_cli.body.field import PARTS, BodySDF, part_of_bone
from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.model.phorhum import build_model

R = 0.2
GAP = 0.1  # between the spheres' surfaces
CENTRE = np.array(camera.BOX_CENTER)


@pytest.fixture(scope="module")
def two_spheres() -> BodySDF:
    s = trimesh.creation.icosphere(subdivisions=4, radius=R)
    off = np.array([R + GAP / 2, 0.0, 0.0])
    v = np.concatenate([s.vertices - off, s.vertices + off]) + CENTRE
    f = np.concatenate([s.faces, s.faces + len(s.vertices)])
    # rest-pose coordinates: the sphere's own, shifted apart as the parts are
    body = BodySDF(v, f, canonical=v - CENTRE, max_dist=0.3)
    body.set_parts(np.r_[np.zeros(len(s.faces), int), np.ones(len(s.faces), int)])
    return body


def _line(n=401, y=0.23, half=0.04):
    """Points (n, 3) crossing the mid-plane x = 0 at height y above the spheres' centre line
    (just above the gap: in the band where clothing bridging two limbs would be)."""
    x = np.linspace(-half, half, n)
    return torch.tensor(CENTRE + np.stack([x, np.full(n, y), np.zeros(n)], 1), dtype=torch.float32)


def _model(blend: float):
    torch.manual_seed(1)
    m = build_model(dataclasses.replace(ModelConfig.tiny(), prior="body", body_blend=blend)).eval()
    with torch.no_grad():  # a residual that depends strongly on its inputs (the trained one does)
        m.field.out.weight.normal_(0.0, 0.3)
    return m


def _sdf(m, body, p):
    enc = m.encode(torch.full((1, 3, m.cfg.image_size, m.cfg.image_size), 0.5))
    enc.body = [body]
    with torch.no_grad():
        return m.query_sdf(enc, p[None])[0].numpy()


def test_other_part_is_the_nearest_point_on_the_other_sphere(two_spheres):
    p = _line(n=5)
    near = two_spheres.features(p)[:, 0].abs().numpy()
    c, n, r, d = two_spheres.other_part(p.numpy(), near, within=0.5)
    # every point of the line is nearest to one sphere; the other's point lies on the other side
    assert (np.sign(c[:, 0] - CENTRE[0]) != np.sign(p[:, 0].numpy() - CENTRE[0]))[[0, 1, 3, 4]].all()
    other_centre = CENTRE + np.sign(c[:, 0] - CENTRE[0])[:, None] * [R + GAP / 2, 0.0, 0.0]
    true = np.linalg.norm(p.numpy() - other_centre, axis=1) - R
    assert np.abs(d - true).max() < 2e-3  # the other sphere's distance, within a facet
    assert d[2] == pytest.approx(near[2], abs=2e-3)  # on the mid-plane both are as near
    _, _, _, d_far = two_spheres.other_part(p.numpy(), near, within=0.001)
    assert (d_far[[0, 4]] > 1e8).all()  # off the mid-plane the other sphere is farther than 1 mm more


def test_blend_removes_the_jump_of_f_at_the_mid_plane(two_spheres):
    p = _line()
    step = float(p[1, 0] - p[0, 0])  # 0.2 mm
    hard = np.abs(np.diff(_sdf(_model(0.0), two_spheres, p)))
    soft = np.abs(np.diff(_sdf(_model(0.02), two_spheres, p)))
    # without the blend the SDF jumps at the mid-plane by far more than a distance can change
    assert hard.max() > 20 * step
    # with it, it changes continuously: a slope of at most a few across the 2 cm blend
    assert soft.max() < 5 * step
    assert soft.max() < hard.max() / 10


def test_blend_changes_nothing_away_from_the_seam(two_spheres):
    g = np.random.default_rng(0)
    d = g.normal(size=(300, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 0] = -np.abs(d[:, 0]) - 0.3  # the far side of the left sphere
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = torch.tensor(CENTRE - [R + GAP / 2, 0, 0] + d * g.uniform(R - 0.02, R + 0.05, (300, 1)), dtype=torch.float32)
    assert np.array_equal(_sdf(_model(0.02), two_spheres, p), _sdf(_model(0.0), two_spheres, p))


def test_blend_keeps_normals_differentiable(two_spheres):
    m = _model(0.02)
    enc = m.encode(torch.full((1, 3, m.cfg.image_size, m.cfg.image_size), 0.5))
    enc.body = [two_spheres]
    sdf, _, grad = m.query_with_normals(enc, _line(n=41)[None])
    assert torch.isfinite(grad).all() and float(grad.norm(dim=-1).min()) > 0.1


def test_anny_bones_map_onto_five_parts():
    assert [PARTS[part_of_bone(b)] for b in ("upperarm01.L", "finger2-3.R", "toe1-1.L", "lowerleg01.R",
                                             "clavicle.L", "spine03", "head")] == \
        ["arm.L", "arm.R", "leg.L", "leg.R", "torso", "torso", "torso"]


def test_negative_blend_is_refused():
    with pytest.raises(ConfigError, match="body_blend"):
        dataclasses.replace(ModelConfig.tiny(), prior="body", body_blend=-0.01)


def test_blended_normal_is_the_blend_of_the_two_parts_normals(two_spheres):
    """Near the mid-plane the normal is the weighted mean of what each part's field gives there
    (the weight held fixed in the gradient), not tilted by the weight's own change where the two
    fields disagree."""
    tau = 0.02
    m, m0 = _model(tau), _model(0.0)
    p = _line(n=2, half=0.004)[1:2]  # 4 mm right of the mid-plane, above the gap

    def grad(model, body):
        enc = model.encode(torch.full((1, 3, model.cfg.image_size, model.cfg.image_size), 0.5))
        enc.body = [body]
        return model.query_with_normals(enc, p[None])[2][0, 0]

    # each part's own field: the two-sphere body with the other sphere left out
    half = len(two_spheres.faces) // 2
    left, right = (BodySDF(two_spheres.vertices, two_spheres.faces[k * half:(k + 1) * half],
                           canonical=two_spheres.canonical, max_dist=0.3) for k in (0, 1))
    d_near, d_far = (float(b.features(p)[0, 0]) for b in (right, left))
    t = (abs(d_far) - abs(d_near)) / tau
    w = 0.5 * (1.0 - t * t * (3.0 - 2.0 * t))
    assert 0.05 < w < 0.45  # inside the blend, where the weight changes
    want = (1.0 - w) * grad(m0, right) + w * grad(m0, left)
    assert torch.allclose(grad(m, two_spheres), want, atol=1e-4)


def test_the_body_alone_is_not_blended(two_spheres):
    """``evaluate --no-residual`` (residual_scale 0) scores the fitted body itself: its SDF is the
    body's distance, seams and all, with or without the blend."""
    p = _line()
    m = _model(0.02)
    m.field.residual_scale = 0.0
    assert np.array_equal(_sdf(m, two_spheres, p), two_spheres.features(p)[:, 0].detach().numpy())
