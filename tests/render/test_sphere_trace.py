"""Sphere tracing against an analytic sphere: depths, misses, and the Yariv gradient."""
from __future__ import annotations

import torch
import torch.nn as nn

from phorhum_cli import camera
from phorhum_cli.render.sphere_trace import (differentiable_intersection, point_sdf, ray_box, sign_test,
                                             sphere_trace, trace_front_back)

C = torch.tensor(camera.BOX_CENTER, dtype=torch.float64) + torch.tensor([0.05, -0.03, 0.1], dtype=torch.float64)
RADIUS = 0.4


def sphere_sdf(x: torch.Tensor) -> torch.Tensor:
    return (x - C.to(x)).norm(dim=-1) - RADIUS


def analytic_hits(dirs: torch.Tensor, c=C, r=RADIUS):
    b = (dirs * c).sum(-1)
    disc = b * b - (c @ c - r * r)
    sq = disc.clamp(min=0).sqrt()
    return b - sq, b + sq, disc > 0


def _grid_dirs(n: int = 24) -> torch.Tensor:
    return torch.from_numpy(camera.ray_directions(n, n)).reshape(-1, 3)  # (n*n, 3) float64


def test_ray_box_contains_the_volume():
    dirs = _grid_dirs(8)
    t0, t1, hit = ray_box(torch.zeros_like(dirs), dirs)
    assert hit.all()
    lo, hi = camera.box_bounds()
    for t in (t0 + 1e-6, t1 - 1e-6):
        p = (t[..., None] * dirs).numpy()
        assert (p >= lo - 1e-6).all() and (p <= hi + 1e-6).all()
    # central ray enters at z = 1.8 and leaves at z = 3.8
    centre = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
    a, b, _ = ray_box(torch.zeros_like(centre), centre)
    assert abs(float(a) - 1.8) < 1e-9 and abs(float(b) - 3.8) < 1e-9


def test_front_and_back_depths_match_analytic_sphere():
    dirs = _grid_dirs(24)
    tr = trace_front_back(point_sdf(sphere_sdf), dirs, n_sign=64, n_steps=40, eps=1e-4)
    t_f, t_b, inside = analytic_hits(dirs)
    # a ray counts for the test if it clearly hits (not grazing)
    clear = (t_b - t_f) > 0.1
    assert clear.sum() > 30
    assert (tr["d_min"][clear] < 0).all()
    assert tr["hit_front"][clear].all() and tr["hit_back"][clear].all()
    assert torch.allclose(tr["t_front"][clear], t_f[clear], atol=5e-4)
    assert torch.allclose(tr["t_back"][clear], t_b[clear], atol=5e-4)
    # rays that miss: positive sign-test minimum and no hit
    miss = ~inside
    assert miss.sum() > 50
    assert (tr["d_min"][miss] > 0).all()
    assert not tr["hit_front"][miss].any()


def test_sign_test_min_is_close_to_true_min():
    dirs = _grid_dirs(12)
    o = torch.zeros_like(dirs)
    t0, t1, _ = ray_box(o, dirs)
    d_min, t_min, _ = sign_test(point_sdf(sphere_sdf), o, dirs, t0, t1, 256)
    # exact min of |x - c| - r along a ray is the distance of c to the ray, minus r
    b = (dirs * C).sum(-1)
    true = (C @ C - b * b).clamp(min=0).sqrt() - RADIUS
    assert torch.allclose(d_min, true.to(d_min), atol=5e-3)


def test_sphere_trace_converges_from_inside_overshoot():
    # start every ray beyond the front surface (inside the sphere): negative steps bring it back
    dirs = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
    c = torch.tensor(camera.BOX_CENTER, dtype=torch.float64)
    sdf = lambda x: (x - c).norm(dim=-1) - 0.4  # noqa: E731
    t, hit = sphere_trace(point_sdf(sdf), torch.zeros_like(dirs), dirs, torch.tensor([1.8], dtype=torch.float64),
                          torch.tensor([3.8], dtype=torch.float64), 20, 1e-6,
                          t_start=torch.tensor([2.6], dtype=torch.float64))
    assert hit.all() and abs(float(t) - 2.4) < 1e-6


class SphereModel(nn.Module):
    """Stand-in for Phorhum: a sphere whose radius and centre are parameters."""

    def __init__(self):
        super().__init__()
        self.radius = nn.Parameter(torch.tensor(RADIUS, dtype=torch.float64))
        self.center = nn.Parameter(C.clone())

    def query_sdf(self, enc, x):
        return (x - self.center).norm(dim=-1) - self.radius

    def query(self, enc, x):
        return self.query_sdf(enc, x), None

    def query_with_normals(self, enc, x, create_graph=False):
        with torch.enable_grad():
            p = x if x.requires_grad else x.detach().requires_grad_(True)
            d = self.query_sdf(enc, p)
            (g,) = torch.autograd.grad(d.sum(), p, create_graph=create_graph)
        return d, None, g


def test_differentiable_intersection_gradient_matches_finite_differences():
    m = SphereModel()
    dirs = _grid_dirs(12)
    t_f, t_b, inside = analytic_hits(dirs)
    keep = (t_b - t_f) > 0.2  # not grazing: |n . r| well above the 0.05 guard
    dirs = dirs[keep]  # (K, 3)
    weights = torch.linspace(0.5, 1.5, dirs.shape[0] * 3, dtype=torch.float64).view(1, -1, 3)

    def objective(front: bool):
        d = dirs if front else -dirs
        tr = trace_front_back(point_sdf(lambda x: m.query_sdf(None, x)), dirs, 64, 40, 1e-9)
        t = tr["t_front"] if front else tr["t_back"]
        x_hat, _, _ = differentiable_intersection(m, None, (t[:, None] * dirs)[None], d[None])  # (1, K, 3)
        return (x_hat * weights).sum(), t

    for front in (True, False):
        val, _ = objective(front)
        m.zero_grad()
        val.backward()
        g_auto = torch.cat([m.radius.grad.view(1), m.center.grad.view(3)])
        # finite differences of the exact intersection point w.r.t. radius and centre
        g_fd = []
        h = 1e-6
        params = [(m.radius, None)] + [(m.center, i) for i in range(3)]
        for p, i in params:
            vals = []
            for s in (h, -h):
                c = C.clone()
                r = RADIUS
                if i is None:
                    r += s
                else:
                    c[i] += s
                tf, tb, _ = analytic_hits(dirs, c, r)
                t = tf if front else tb
                vals.append(float(((t[..., None] * dirs) * weights).sum()))
            g_fd.append((vals[0] - vals[1]) / (2 * h))
        g_fd = torch.tensor(g_fd, dtype=torch.float64)
        assert torch.allclose(g_auto, g_fd, rtol=1e-4, atol=1e-6), (front, g_auto, g_fd)
        # front hits move towards the camera when the sphere grows, back hits away
        assert (g_auto[0] < 0) if front else (g_auto[0] > 0)


def test_ray_sdf_equals_point_queries_of_the_network():
    from phorhum_cli.config import ModelConfig
    from phorhum_cli.model.phorhum import build_model
    from phorhum_cli.render.sphere_trace import RaySdf, render_views

    torch.manual_seed(0)
    model = build_model(ModelConfig.tiny()).eval()
    enc = model.encode(torch.rand(2, 3, 32, 32))
    dirs = torch.from_numpy(camera.ray_directions(4, 4)).float().reshape(1, -1, 3).expand(2, -1, 3)  # (2, 16, 3)
    f = RaySdf(model, enc, dirs)
    ray = torch.arange(32)
    with torch.no_grad():
        for t in (2.0, 2.8, 3.5):
            pts = t * dirs
            assert torch.allclose(f(pts.reshape(-1, 3), ray), model.query_sdf(enc, pts).reshape(-1), atol=1e-5)
    # the untrained field is the r = 0.5 sphere prior: the central pixel hits it at z ~ 2.3
    views = render_views(model, enc, 8, 8, n_sign=32, n_steps=32, eps=1e-3)
    assert views["albedo_front"].shape == (2, 8, 8, 3) and views["mask_front"][:, 3:5, 3:5].all()
    z = views["depth_front"][:, 3:5, 3:5]
    assert ((z > 2.2) & (z < 2.4)).all(), z
