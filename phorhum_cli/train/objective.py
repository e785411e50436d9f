"""The PHORHUM training objective: one module whose forward gives every loss term of a batch.

Wrapping the whole objective in an ``nn.Module`` lets ``DistributedDataParallel`` see a
forward call (it prepares its gradient all-reduce there) although the network is used through
``encode`` / ``query`` / ``shade`` rather than its own forward.
"""
from __future__ import annotations

from contextlib import nullcontext

import torch
import torch.nn as nn

from .. import camera
from ..render.sphere_trace import RaySdf, differentiable_intersection, trace_front_back
from . import losses as L
from .config import TrainConfig


def _batch_bodies(batch: dict) -> list:
    """The (perturbed) true body of every example of a batch as BodySDFs, depth-normalised the
    way the batch's points are (train.data.depth_scale)."""
    import json

    from ..body.field import body_sdf
    from ..body.model import get_body
    from ..body.params import BodyParams

    if "body" not in batch:
        from ..errors import DatasetError

        raise DatasetError("a body-prior model needs each example's body; the dataset gave none")
    body = get_body()
    return [body_sdf(body, BodyParams.from_json(json.loads(s))) for s in batch["body"]]


class PhorhumObjective(nn.Module):
    """forward(batch, w_g1) -> (total loss, {term: detached scalar}) for a Phorhum ``model``."""

    def __init__(self, model: nn.Module, cfg: TrainConfig, perceptual: nn.Module | None = None,
                 autocast_dtype: torch.dtype | None = None) -> None:
        super().__init__()
        self.model = model
        self.cfg = cfg
        self.perceptual = perceptual  # VGGLoss, or None for the 1 - SSIM stand-in
        self.autocast_dtype = autocast_dtype

    def _amp(self, device: torch.device):
        if self.autocast_dtype is None or device.type != "cuda":
            return nullcontext()
        return torch.autocast("cuda", dtype=self.autocast_dtype)

    def forward(self, batch: dict[str, torch.Tensor], w_g1: float
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        cfg, m = self.cfg, self.model
        image = batch["image"]
        dev = image.device
        B = image.shape[0]
        k = m.sharpness
        terms: dict[str, torch.Tensor] = {}

        with self._amp(dev):
            enc = m.encode(image)
        enc.features = enc.features.float()
        enc.code = enc.code.float()
        if m.cfg.prior == "body":
            enc.body = _batch_bodies(batch)

        # --- sparse 3D supervision: surface, near, uniform samples ----------------------
        Ns, Nn = batch["surface_points"].shape[1], batch["near_points"].shape[1]
        pts = torch.cat([batch["surface_points"], batch["near_points"], batch["uniform_points"]], 1)
        with self._amp(dev):
            sdf, alb, grad = m.query_with_normals(enc, pts, create_graph=True)  # (B, N), (B, N, 3), (B, N, 3)
        sdf, alb, grad = sdf.float(), alb.float(), grad.float()
        sdf_s, sdf_f = sdf[:, :Ns], sdf[:, Ns:]
        inside_f = torch.cat([batch["near_inside"], batch["uniform_inside"]], 1)
        terms["g"] = L.surface_loss(sdf_s, grad[:, :Ns], batch["surface_normals"], w_g1, cfg.w_g2)
        terms["l"] = L.sign_loss(sdf_f, inside_f, k)
        terms["e"] = L.eikonal_loss(grad[:, Ns:])
        terms["a"] = L.albedo_loss(alb[:, :Ns], batch["surface_albedo"], alb[:, Ns:Ns + Nn],
                                   batch["near_albedo"], cfg.w_a1, cfg.w_a2)
        total = (terms["g"] + cfg.w_e * terms["e"] + cfg.w_l * terms["l"] + terms["a"])
        with torch.no_grad():
            sdf_u = sdf[:, Ns + Nn:]
            terms["acc_uniform"] = ((sdf_u < 0).float() == batch["uniform_inside"]).float().mean()

        # --- rendering losses on ray-traced patches -------------------------------------
        if cfg.use_rendering:
            total = total + self._rendering(enc, batch, terms, k)

        # --- shading on GT normals and albedo (L_s) -------------------------------------
        if cfg.use_shading and cfg.w_s > 0 and cfg.n_shading_pixels > 0:
            s = m.shade(batch["shade_normal"], enc.code)  # (B, Np, 3)
            valid = batch["shade_valid"][:, None].expand(B, s.shape[1])
            terms["s"] = L.shading_loss(batch["shade_albedo"], s, batch["shade_rgb"], valid)
            total = total + cfg.w_s * terms["s"]

        terms["total"] = total
        return total, {k_: v.detach() for k_, v in terms.items()}

    def _rendering(self, enc, batch, terms, k) -> torch.Tensor:
        cfg, m = self.cfg, self.model
        uv = batch["patch_uv"]  # (B, R, 2)
        B, R, _ = uv.shape
        P = cfg.patch_size
        Q = R // (P * P)
        dirs = camera.ray_directions_ndc(uv)  # (B, R, 3)
        valid = batch["patch_valid"].repeat_interleave(P * P, dim=1)  # (B, R)
        fg = batch["patch_mask"]
        wanted = (fg > 0.5) & (valid > 0.5)  # only foreground rays of kept patches are traced
        tr = trace_front_back(RaySdf(m, enc, dirs), dirs.reshape(B * R, 3), cfg.sign_samples,
                              cfg.trace_steps, cfg.trace_eps, only=wanted.reshape(-1))  # no grad
        tr = {k_: v.view(B, R) for k_, v in tr.items()}
        d_min, t_min = tr["d_min"], tr["t_min"]
        sel = (d_min <= 0) & (fg > 0.5) & (valid > 0.5)  # R_G: found a surface where one is expected
        mf, mb = sel & tr["hit_front"], sel & tr["hit_back"]
        with torch.no_grad():
            terms["hit_front"] = mf.float().sum() / (fg * valid).sum().clamp(min=1)

        # One network pass at the front hits, back hits and sign-test minima: Yariv's
        # differentiable hits for the first two, d(argmin) for the ray sign test (the
        # gradient of a min flows through its argmin).
        x_t = torch.cat([tr["t_front"][..., None] * dirs, tr["t_back"][..., None] * dirs,
                         t_min[..., None] * dirs], 1)  # (B, 3R, 3)
        x_hat, d_t, _ = differentiable_intersection(m, enc, x_t, torch.cat([dirs, -dirs, dirs], 1))
        xf, xb = x_hat[:, :R], x_hat[:, R:2 * R]
        if not cfg.render_geometry:  # the colour terms train colour and light, not the surface
            xf, xb = xf.detach(), xb.detach()
        terms["ray_sign"] = L.sign_loss(d_t[:, 2 * R:], fg, k, valid)
        total = cfg.w_ray_sign * terms["ray_sign"]

        _, alb_f, n_f = m.query_with_normals(enc, xf, create_graph=True)
        _, alb_b = m.query(enc, xb)
        gt_f, gt_b = batch["patch_albedo_front"], batch["patch_albedo_back"]
        terms["r"] = L.render_albedo_loss(alb_f, gt_f, mf, alb_b, gt_b, mb)
        total = total + cfg.w_r * terms["r"]

        if cfg.w_vgg > 0:
            # Missed pixels take the target's value, so only traced pixels carry error.
            pf = torch.where(mf[..., None], alb_f, gt_f)
            pb = torch.where(mb[..., None], alb_b, gt_b)
            img = lambda t: t.reshape(B * Q, P, P, 3).permute(0, 3, 1, 2)  # noqa: E731  (BQ, 3, P, P)
            pred = torch.cat([img(pf), img(pb)])
            target = torch.cat([img(gt_f), img(gt_b)])
            if self.perceptual is not None:
                terms["vgg"] = self.perceptual(pred, target)
            else:
                terms["vgg"] = L.structural_loss(pred, target)
            total = total + cfg.w_vgg * terms["vgg"]

        if self.cfg.use_shading and cfg.w_c > 0:
            shade_f = m.shade(n_f if cfg.render_geometry else n_f.detach(), enc.code)
            terms["c"] = L.shading_loss(alb_f, shade_f, batch["patch_rgb"], mf)
            total = total + cfg.w_c * terms["c"]
        return total
