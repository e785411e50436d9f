"""Sphere tracing of a (learned) signed distance field inside the reconstruction box.

Used by training (patch rendering losses, paper §3.2) and for validation / evaluation renders.
Device-agnostic. Rays are flat: origins, dirs (N, 3). A distance function here is a *ray* SDF,
``sdf_fn(points (M, 3), ray (M,) long) -> (M,)``: it is told which ray each point lies on, so a
network can sample its pixel-aligned feature once per ray (every point of a camera ray projects
to the same pixel) and run only its MLP per step. ``point_sdf(f)`` adapts a plain f(points).
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from .. import camera

SdfFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def point_sdf(f: Callable[[torch.Tensor], torch.Tensor]) -> SdfFn:
    """Ray SDF of a plain distance function f(points (M, 3)) -> (M,)."""
    return lambda points, ray: f(points)


class RaySdf:
    """Ray SDF of a Phorhum network for camera rays: features sampled once per ray.

    model : Phorhum; enc : its Encoding of B images; dirs : (B, N, 3) unit camera rays. Ray r of
    the flat numbering is (b, n) = divmod(r, N). Gradients flow if called with grad enabled.
    """

    def __init__(self, model, enc, dirs: torch.Tensor) -> None:
        B, N, _ = dirs.shape
        self.model = model
        # any point on the ray gives the same projection; use a point inside the volume
        z = model.sample_features(enc, dirs * camera.SUBJECT_DISTANCE)  # (B, N, C)
        self.z = z.reshape(B * N, -1)  # (BN, C)
        self.N = N
        self.bodies = enc.body if model.cfg.prior == "body" else None

    def _body(self, points: torch.Tensor, ray: torch.Tensor) -> torch.Tensor | None:
        """Body features (M, 7) of points on rays ``ray`` (M,), each from its own image's body."""
        if self.bodies is None:
            return None
        b = torch.div(ray, self.N, rounding_mode="floor")
        out = points.new_zeros(len(points), 7)
        for i in torch.unique(b).tolist():
            sel = b == i
            out[sel] = self.bodies[i].features(points[sel])
        return out

    def __call__(self, points: torch.Tensor, ray: torch.Tensor) -> torch.Tensor:
        m = self.model
        sdf, _ = m.field(self.z[ray], camera.normalise_points(points), points, m.center, self._body(points, ray))
        return sdf


def ray_box(origins: torch.Tensor, dirs: torch.Tensor, bounds=None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Entry and exit distances of rays through an axis-aligned box (slab method).

    origins, dirs : (..., 3); bounds : (2, 3) array-like (default camera.box_bounds()).
    Returns (t_near (...), t_far (...), hit (...) bool); t_near is clamped at 0.
    """
    if bounds is None:
        bounds = camera.box_bounds()
    b = torch.as_tensor(bounds, dtype=origins.dtype, device=origins.device)
    safe = torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    inv = 1.0 / safe
    t0 = (b[0] - origins) * inv  # (..., 3)
    t1 = (b[1] - origins) * inv
    t_near = torch.minimum(t0, t1).amax(dim=-1).clamp(min=0.0)
    t_far = torch.maximum(t0, t1).amin(dim=-1)
    return t_near, t_far, t_far > t_near


@torch.no_grad()
def sign_test(sdf_fn: SdfFn, origins: torch.Tensor, dirs: torch.Tensor, t_near: torch.Tensor,
              t_far: torch.Tensor, n_samples: int, chunk: int = 1 << 18
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Minimum SDF over ``n_samples`` equally spaced points in [t_near, t_far] along each ray.

    origins, dirs : (N, 3); t_near, t_far : (N,).
    Returns (d_min (N,), t_min (N,) where it was found, t_first (N,) the first sample with
    d < 0, or t_far where none). No gradient: callers re-query at t_min to get one (the gradient
    of a min flows only through its argmin anyway).
    """
    N = origins.shape[0]
    s = torch.linspace(0.0, 1.0, n_samples, device=origins.device, dtype=origins.dtype)
    ts = t_near[:, None] + (t_far - t_near)[:, None] * s  # (N, S)
    pts = (origins[:, None, :] + ts[..., None] * dirs[:, None, :]).reshape(-1, 3)  # (N*S, 3)
    ray = torch.arange(N, device=origins.device).repeat_interleave(n_samples)  # (N*S,)
    d = torch.cat([sdf_fn(pts[i:i + chunk], ray[i:i + chunk]).float()
                   for i in range(0, pts.shape[0], chunk)]).view(N, n_samples)  # (N, S)
    d_min, i_min = d.min(dim=-1)
    t_min = ts.gather(-1, i_min[:, None])[:, 0]
    neg = d < 0
    first = torch.where(neg.any(dim=-1), neg.float().argmax(dim=-1), torch.full_like(i_min, n_samples - 1))
    t_first = ts.gather(-1, first[:, None])[:, 0]
    return d_min, t_min, t_first


@torch.no_grad()
def sphere_trace(sdf_fn: SdfFn, origins: torch.Tensor, dirs: torch.Tensor, t_near: torch.Tensor,
                 t_far: torch.Tensor, n_steps: int = 32, eps: float = 2e-3,
                 t_start: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance t to the zero level set along each ray, and whether it converged there.

    origins, dirs : (N, 3) (dirs unit length); t_near, t_far : (N,).
    Starts at ``t_start`` (default t_near) and steps t += d(o + t r). A learned SDF may
    overshoot into the interior; the negative distance there steps back, so the tracer
    converges from either side. Only rays still moving are queried. Returns
    (t (N,) clamped to [t_near, t_far], hit (N,) bool: |d| < eps at t, inside the box).
    """
    t = (t_near if t_start is None else t_start).clone()
    d = torch.full_like(t, float("inf"))
    idx = torch.nonzero(t_far > t_near)[:, 0]  # active rays
    for _ in range(n_steps + 1):
        if idx.numel() == 0:
            break
        ti = t[idx]
        di = sdf_fn(origins[idx] + ti[:, None] * dirs[idx], idx).float().to(t.dtype)
        d[idx] = di
        t[idx] = torch.minimum(torch.maximum(ti + di, t_near[idx]), t_far[idx])
        idx = idx[di.abs() >= eps * 0.1]
    # t moved once more after the last evaluation of the rays still active: re-evaluate them
    # (converged rays took one last step of |d| < eps/10 after their final evaluation: fine)
    if idx.numel():
        d[idx] = sdf_fn(origins[idx] + t[idx, None] * dirs[idx], idx).float().to(t.dtype)
    hit = (d.abs() < eps) & (t_far > t_near)
    return t, hit


def differentiable_intersection(model, enc, x_t: torch.Tensor, dirs: torch.Tensor
                                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Make a sphere-traced hit differentiable w.r.t. the network (Yariv et al. 2020):

        x_hat = x_t - r / (n_t . r) * d(x_t),

    with x_t and n_t held constant and d(x_t) carrying the gradient (value of x_hat == x_t at
    convergence). One network pass. ``model`` needs ``query(enc, points) -> (sdf, albedo)``.
    x_t, dirs : (B, N, 3) -> (x_hat (B, N, 3), d(x_t) (B, N) with gradient, n_t (B, N, 3) detached).
    """
    with torch.enable_grad():
        p = x_t.detach().requires_grad_(True)
        d, _ = model.query(enc, p)  # (B, N), with gradient to parameters
        (n_t,) = torch.autograd.grad(d.sum(), p, retain_graph=True)
    n_t = n_t.detach()
    denom = (n_t * dirs).sum(dim=-1)
    # Grazing rays (n . r ~ 0) would explode; keep the sign but bound the magnitude.
    denom = torch.where(denom.abs() < 0.05, torch.where(denom < 0, -0.05, 0.05) * torch.ones_like(denom), denom)
    x_hat = p.detach() - dirs / denom[..., None] * d[..., None]
    return x_hat, d, n_t


def trace_front_back(sdf_fn: SdfFn, dirs: torch.Tensor, n_sign: int, n_steps: int, eps: float,
                     only: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """Sign test + front and back sphere traces of camera rays (camera at the origin).

    dirs : (N, 3) unit; only : (N,) bool, rays worth tracing (default all). Only rays whose
    sign test found a surface (d_min <= 0) and in ``only`` are sphere traced; the others get
    hit = False. Returns a dict of (N,) tensors: ``d_min``, ``t_min`` (sign test), ``t_front``,
    ``hit_front``, ``t_back``, ``hit_back`` (t along +dirs from the camera), and ``t_near``,
    ``t_far`` (box entry / exit). ``sdf_fn`` is called with ray indices into dirs.
    """
    origins = torch.zeros_like(dirs)
    t_near, t_far, _ = ray_box(origins, dirs)
    d_min, t_min, t_first = sign_test(sdf_fn, origins, dirs, t_near, t_far, n_sign)
    trace = d_min <= 0
    if only is not None:
        trace = trace & only
    t_end = torch.where(trace, t_far, t_near)  # t_end == t_near: not traced
    # Front: start at the sample before the first negative one, so a thin surface hidden
    # between two steps of a non-Lipschitz field is not stepped over.
    spacing = (t_far - t_near) / (n_sign - 1)
    start_f = torch.maximum(t_first - spacing, t_near)
    t_f, hit_f = sphere_trace(sdf_fn, origins, dirs, t_near, t_end, n_steps, eps, t_start=start_f)
    # Back: from behind the box back towards the camera, along -r.
    o_back = t_far[:, None] * dirs
    span = t_end - t_near
    s_b, hit_b = sphere_trace(sdf_fn, o_back, -dirs, torch.zeros_like(span), span, n_steps, eps)
    return {"d_min": d_min, "t_min": t_min, "t_front": t_f, "hit_front": hit_f, "t_back": t_far - s_b,
            "hit_back": hit_b, "t_near": t_near, "t_far": t_far}


@torch.no_grad()
def render_views(model, enc, height: int, width: int, n_sign: int = 64, n_steps: int = 32,
                 eps: float = 2e-3, chunk: int = 4096) -> dict[str, torch.Tensor]:
    """Front and back albedo and normal images of the reconstruction, by sphere tracing.

    enc : the Encoding of a batch of B images. Returns float tensors
    ``albedo_front``, ``albedo_back`` (B, H, W, 3) in [0, 1] (0 on background),
    ``normal_front``, ``normal_back`` (B, H, W, 3) unit camera-frame normals (0 on background),
    ``mask_front``, ``mask_back`` (B, H, W) bool, ``depth_front`` (B, H, W) z in metres (0 off).
    """
    from ..io.memory import keep_freed_memory

    keep_freed_memory()  # each chunk's sign-test samples (MBs) reuse the last chunk's memory
    B = enc.features.shape[0]
    dev = enc.features.device
    uu, vv = camera.pixel_ndc(height, width)
    uv = torch.stack([torch.from_numpy(uu), torch.from_numpy(vv)], dim=-1).float().to(dev)  # (H, W, 2)
    dirs_all = camera.ray_directions_ndc(uv.reshape(-1, 2))  # (HW, 3)
    out = {k: [] for k in ("albedo_front", "albedo_back", "normal_front", "normal_back",
                           "mask_front", "mask_back", "depth_front")}
    for s in range(0, dirs_all.shape[0], chunk):
        dirs = dirs_all[s:s + chunk][None].expand(B, -1, 3).contiguous()  # (B, n, 3)
        tr = trace_front_back(RaySdf(model, enc, dirs), dirs.reshape(-1, 3), n_sign, n_steps, eps)
        tr = {k: v.view(B, -1) for k, v in tr.items()}  # (B, n)
        found = tr["d_min"] < 0
        for side in ("front", "back"):
            t = tr[f"t_{side}"]
            hit = tr[f"hit_{side}"] & found
            x = t[..., None] * dirs
            _, alb, n = model.query_with_normals(enc, x)
            n = F.normalize(n, dim=-1)
            out[f"albedo_{side}"].append(torch.where(hit[..., None], alb, torch.zeros_like(alb)))
            out[f"normal_{side}"].append(torch.where(hit[..., None], n, torch.zeros_like(n)))
            out[f"mask_{side}"].append(hit)
            if side == "front":
                out["depth_front"].append(torch.where(hit, x[..., 2], torch.zeros_like(t)))
    res = {}
    for k, v in out.items():
        t = torch.cat(v, dim=1)
        res[k] = t.reshape(B, height, width, *t.shape[2:])
    return res
