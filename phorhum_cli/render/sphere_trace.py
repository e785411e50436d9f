"""Sphere tracing of a (learned) signed distance field inside the reconstruction box.

Used by training (patch rendering losses, paper §3.2) and for validation / evaluation renders.
All functions are batched over leading dimensions and device-agnostic. ``sdf_fn`` maps points
(..., 3) to distances (...) with the same leading shape, e.g. ``lambda x: model.query_sdf(enc, x)``
for points (B, N, 3).
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn.functional as F

from .. import camera

SdfFn = Callable[[torch.Tensor], torch.Tensor]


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
              t_far: torch.Tensor, n_samples: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Minimum SDF over ``n_samples`` equally spaced points in [t_near, t_far] along each ray.

    origins, dirs : (..., 3); t_near, t_far : (...).
    Returns (d_min (...), t_min (...) where it was found, t_first (...) the first sample with
    d < 0, or t_far where none). No gradient: callers re-query at t_min to get one (the gradient
    of a min flows only through its argmin anyway).
    """
    s = torch.linspace(0.0, 1.0, n_samples, device=origins.device, dtype=origins.dtype)
    ts = t_near[..., None] + (t_far - t_near)[..., None] * s  # (..., S)
    lead = origins.shape[:-1]
    pts = origins[..., None, :] + ts[..., None] * dirs[..., None, :]  # (..., S, 3)
    d = sdf_fn(pts.reshape(*lead[:-1], -1, 3) if len(lead) > 1 else pts.reshape(-1, 3))
    d = d.reshape(*lead, n_samples).float()  # (..., S)
    d_min, i_min = d.min(dim=-1)
    t_min = ts.gather(-1, i_min[..., None])[..., 0]
    neg = d < 0
    first = torch.where(neg.any(dim=-1), neg.float().argmax(dim=-1), torch.full_like(i_min, n_samples - 1))
    t_first = ts.gather(-1, first[..., None])[..., 0]
    return d_min, t_min, t_first


@torch.no_grad()
def sphere_trace(sdf_fn: SdfFn, origins: torch.Tensor, dirs: torch.Tensor, t_near: torch.Tensor,
                 t_far: torch.Tensor, n_steps: int = 32, eps: float = 2e-3,
                 t_start: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance t to the zero level set along each ray, and whether it converged there.

    origins, dirs : (..., 3) (dirs unit length); t_near, t_far : (...).
    Starts at ``t_start`` (default t_near) and steps t += d(o + t r). A learned SDF may
    overshoot into the interior; the negative distance there steps back, so the tracer
    converges from either side. Returns (t (...) clamped to [t_near, t_far], hit (...) bool):
    hit means |d| < eps at the final t and t_near <= t <= t_far.
    """
    t = (t_near if t_start is None else t_start).clone()
    active = t_far > t_near
    d = torch.full_like(t, float("inf"))
    for _ in range(n_steps):
        d = sdf_fn(origins + t[..., None] * dirs).float().reshape(t.shape)
        step = torch.where(active, d, torch.zeros_like(d))
        t = torch.minimum(torch.maximum(t + step, t_near), t_far)
        active = active & (d.abs() >= eps * 0.1)
    d = sdf_fn(origins + t[..., None] * dirs).float().reshape(t.shape)
    hit = (d.abs() < eps) & (t_far > t_near)
    return t, hit


def differentiable_intersection(model, enc, x_t: torch.Tensor, dirs: torch.Tensor
                                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Make a sphere-traced hit differentiable w.r.t. the network (Yariv et al. 2020):

        x_hat = x_t - r / (n_t . r) * d(x_t),

    with x_t and n_t held constant and d(x_t) carrying the gradient (value of x_hat == x_t at
    convergence). x_t, dirs : (B, N, 3) -> (x_hat (B, N, 3), sdf at x_t (B, N), n_t (B, N, 3)).
    """
    x_t = x_t.detach()
    _, _, n_t = model.query_with_normals(enc, x_t, create_graph=False)
    n_t = n_t.detach()
    d = model.query_sdf(enc, x_t)  # (B, N), with gradient to parameters
    denom = (n_t * dirs).sum(dim=-1)
    # Grazing rays (n . r ~ 0) would explode; keep the sign but bound the magnitude.
    denom = torch.where(denom.abs() < 0.05, torch.where(denom < 0, -0.05, 0.05) * torch.ones_like(denom), denom)
    x_hat = x_t - dirs / denom[..., None] * d[..., None]
    return x_hat, d, n_t


def trace_front_back(sdf_fn: SdfFn, dirs: torch.Tensor, n_sign: int, n_steps: int, eps: float
                     ) -> dict[str, torch.Tensor]:
    """Sign test + front and back sphere traces of camera rays (camera at the origin).

    dirs : (B, N, 3) unit. Returns a dict of (B, N) tensors: ``d_min``, ``t_min`` (sign test),
    ``t_front``, ``hit_front``, ``t_back``, ``hit_back`` (t along +dirs from the camera), and
    ``t_near``, ``t_far`` (box entry / exit).
    """
    origins = torch.zeros_like(dirs)
    t_near, t_far, _ = ray_box(origins, dirs)
    d_min, t_min, t_first = sign_test(sdf_fn, origins, dirs, t_near, t_far, n_sign)
    # Front: start at the last sample before the first negative one, so a thin surface hidden
    # between samples of a non-Lipschitz field is not stepped over.
    spacing = (t_far - t_near) / (n_sign - 1)
    start_f = torch.maximum(t_first - spacing, t_near)
    t_f, hit_f = sphere_trace(sdf_fn, origins, dirs, t_near, t_far, n_steps, eps, t_start=start_f)
    # Back: from behind the box back towards the camera, along -r.
    o_back = t_far[..., None] * dirs
    span = t_far - t_near
    s_b, hit_b = sphere_trace(sdf_fn, o_back, -dirs, torch.zeros_like(span), span, n_steps, eps)
    t_b = t_far - s_b
    return {"d_min": d_min, "t_min": t_min, "t_front": t_f, "hit_front": hit_f, "t_back": t_b,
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
    B = enc.features.shape[0]
    dev = enc.features.device
    uu, vv = camera.pixel_ndc(height, width)
    uv = torch.stack([torch.from_numpy(uu), torch.from_numpy(vv)], dim=-1).float().to(dev)  # (H, W, 2)
    dirs_all = camera.ray_directions_ndc(uv.reshape(-1, 2))  # (HW, 3)
    out = {k: [] for k in ("albedo_front", "albedo_back", "normal_front", "normal_back",
                           "mask_front", "mask_back", "depth_front")}
    sdf_fn = lambda x: model.query_sdf(enc, x)  # noqa: E731
    for s in range(0, dirs_all.shape[0], chunk):
        dirs = dirs_all[s:s + chunk][None].expand(B, -1, 3).contiguous()  # (B, n, 3)
        tr = trace_front_back(sdf_fn, dirs, n_sign, n_steps, eps)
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
