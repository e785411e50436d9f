"""Albedo scores of one generated example for both sources, ``photo`` and ``network``.

* **front, seen pixels**: every pixel whose camera ray hits the reconstruction and lies in the
  true mask; the albedo there is queried per pixel (as bake queries per texel): the network's
  albedo interpolated from the vertices, or the :class:`~phorhum_cli.texture.photo_albedo.PhotoAlbedo`
  at the hit point. Against the true front albedo map; both images are black outside these
  pixels, and PSNR / SSIM are taken over them.
* **back**: the runner's convention (``back_albedo_*`` of :mod:`.runner`): both meshes turned
  180 degrees, vertex albedo rendered, compared inside the union of the two masks.
* **back, intersection**: the same renders compared only where both meshes are seen, so the
  score is the unseen side's colour, not the silhouettes' overlap.
* **front, union**: the runner's ``albedo_*`` (vertex albedo render, union of the masks), for
  comparison with the evaluation tables.

The example's picture (256² for the generated split) plays the full-resolution photo; the
network sees it at its own input size (128²), matted by the true mask as the runner does, and
the true mask is the photo's matte.
"""
from __future__ import annotations

import numpy as np

from .. import camera
from ..config import MeshConfig
from . import metrics as M


def reconstruct_example(model, ex, resolution: int = 256, body: str = "fit", device="cpu", reconstruct=None,
                        silhouette: bool = False):
    """The :class:`~phorhum_cli.pipeline.Reconstruction` of ``ex`` (runner.Example), as the runner makes it.
    ``silhouette``: kept inside the true mask's cone and inflated to its outline, as ``reconstruct``
    does with a photo's matte by default (``MeshConfig.silhouette``)."""
    from ..pipeline import reconstruct_image
    from .runner import example_body

    run = reconstruct or reconstruct_image
    net_in = ex.image
    if getattr(getattr(model, "cfg", None), "input_matte", False):
        net_in = np.where(ex.mask.astype(bool)[..., None], ex.image, np.uint8(255))
    kw = {}
    if getattr(getattr(model, "cfg", None), "prior", "ellipsoid") == "body":
        from ..errors import NoPersonError

        try:
            kw["body"] = example_body(ex, body, device)
        except NoPersonError:  # as the runner and reconstruct: the body-free network
            from ..io.checkpoints import BODY_FREE_WEIGHTS, load_model

            model = load_model(BODY_FREE_WEIGHTS, device)
    if silhouette and getattr(getattr(model, "cfg", None), "input_matte", False):
        kw["silhouette"] = ex.mask.astype(np.float32)
    return run(model, net_in, MeshConfig(resolution=resolution, silhouette=silhouette), device, **kw)


def score_albedo(rec, ex, cfg=None, true_sh9: np.ndarray | None = None,
                 forward: np.ndarray | None = None, body_canonical: np.ndarray | None = None) -> tuple[dict, dict]:
    """Score both albedo sources of the reconstruction ``rec`` of ``ex`` (runner.Example).

    ``forward`` (3,): the person's facing for the photo albedo's back-of-head rule (what the body
    fit gives ``reconstruct``; None: the rule is off); ``body_canonical`` (V, 3): the fitted
    body's rest-pose coordinates at the reconstruction's vertices (``BodySDF.rest_coordinates``;
    None: colours matched in 3D).

    ``true_sh9`` (9, 3): the example's true light; adds two diagnostic rows of the front score:
    ``truelight`` (the photo albedo with the true light's shading at the reconstructed normals)
    and ``formula`` (I / s with the true light at the true normals: the de-lighting alone).
    Returns (row: metric -> float, pictures: name -> (R, R, 3) float images).
    """
    from ..render.mesh_render import render_mesh, turn_around
    from ..render.raycast import RayCaster
    from ..texture.photo_albedo import PhotoAlbedo, PhotoAlbedoConfig
    from .runner import _mesh

    cfg = cfg or PhotoAlbedoConfig()
    R = ex.image.shape[0]
    mask = ex.mask.astype(bool)
    row: dict = {"example": ex.name, "vertices": int(len(rec.vertices))}
    if len(rec.faces) == 0:
        return row, {}
    pa = PhotoAlbedo(rec.vertices, rec.faces, rec.normals, rec.shading, rec.albedo, ex.image,
                     mask.astype(np.float32), cfg, forward=forward, body_canonical=body_canonical)
    gt = ex.albedo_front.astype(np.float32) / 255.0

    # front, per pixel at the first hits
    dirs = camera.ray_directions(R, R).reshape(-1, 3)
    h = RayCaster(rec.vertices, rec.faces).first_hits(np.zeros_like(dirs), dirs)
    hit = h.hit
    pts = dirs[hit] * h.t[hit][:, None]
    fv = rec.faces[h.face[hit]]
    bary = h.bary[hit][:, :, None].astype(np.float32)
    seen = hit.reshape(R, R) & mask
    net_px = (rec.albedo[fv] * bary).sum(1)
    photo_px, w_px = pa.query(pts, network_albedo=net_px)
    front = {}
    for name, vals in (("network", net_px), ("photo", photo_px)):
        img = np.zeros((R * R, 3), np.float32)
        img[hit] = vals
        front[name] = img.reshape(R, R, 3) * seen[..., None]
    gt_seen = gt * seen[..., None]
    for name in ("network", "photo"):
        row[f"{name}_front_psnr"] = M.psnr(gt_seen, front[name], seen)
        row[f"{name}_front_ssim"] = M.ssim(gt_seen, front[name], seen)
        # diagnostic: the same after the one brightness gain that fits best (least squares over
        # the seen pixels): what is left once the albedo-times-light scale, which one photo
        # cannot fix, is taken out
        a, b = front[name][seen], gt_seen[seen]
        gain = float((a * b).sum() / max(float((a * a).sum()), 1e-12))
        row[f"{name}_front_bestgain_psnr"] = M.psnr(gt_seen, np.clip(front[name] * gain, 0.0, 1.0), seen)
        row[f"{name}_front_bestgain"] = gain
    if true_sh9 is not None:
        from ..render import sh as SH
        from ..texture.photo_albedo import delight

        st = SH.shading(rec.normals, true_sh9).astype(np.float32)
        import dataclasses

        # the true light needs no correction toward the network's colour, nor a refit
        pt = PhotoAlbedo(rec.vertices, rec.faces, rec.normals, st, rec.albedo, ex.image, mask.astype(np.float32),
                         dataclasses.replace(cfg, network_colour_trust=0.0, light_refit=False))
        img = np.zeros((R * R, 3), np.float32)
        img[hit] = pt.query(pts, network_albedo=net_px)[0]
        img = img.reshape(R, R, 3) * seen[..., None]
        form = delight(ex.image, SH.shading(ex.normal_front, true_sh9), cfg.shading_floor) * seen[..., None]
        for name, im in (("truelight", img), ("formula", form)):
            row[f"{name}_front_psnr"] = M.psnr(gt_seen, im, seen)
            row[f"{name}_front_ssim"] = M.ssim(gt_seen, im, seen)
    row["seen_pixels"] = int(seen.sum())
    wimg = np.zeros(R * R, np.float32)
    wimg[hit] = w_px
    row["photo_weight_mean"] = float(wimg.reshape(R, R)[seen].mean())

    # back and front-union renders of vertex albedo
    gt_mesh = _mesh(ex.vertices, ex.faces)
    center = (gt_mesh.bounds[0] + gt_mesh.bounds[1]) / 2.0
    gt_alb = ex.mesh_albedo.astype(np.float32) / 255.0
    gt_back, gt_back_mask = render_mesh(turn_around(ex.vertices, center), ex.faces, gt_alb, R, R)
    gt_back[~gt_back_mask] = 0.0
    back_v = turn_around(rec.vertices, center)
    pics = {"input": ex.image.astype(np.float32) / 255.0, "gt_front": gt_seen, "gt_back": gt_back}
    vert = {"network": rec.albedo, "photo": pa.vertex_albedo()}
    for name, va in vert.items():
        img, m = render_mesh(back_v, rec.faces, va, R, R)
        img[~m] = 0.0
        union = gt_back_mask | m
        row[f"{name}_back_psnr"] = M.psnr(gt_back, img, union)
        row[f"{name}_back_ssim"] = M.ssim(gt_back, img, union)
        row[f"{name}_back_inter_psnr"] = M.psnr(gt_back, img, gt_back_mask & m)
        fimg, fm = render_mesh(rec.vertices, rec.faces, va, R, R)
        fimg[~fm] = 0.0
        fu = mask | fm
        row[f"{name}_front_union_psnr"] = M.psnr(gt * mask[..., None], fimg, fu)
        pics[f"{name}_front"] = front[name]
        pics[f"{name}_back"] = img
    return row, pics


def albedo_sheet(pics: dict) -> np.ndarray:
    """One picture per example: input | true | network | photo, front row then back row: (2R, 4R, 3)."""
    R = pics["input"].shape[0]
    blank = np.ones((R, R, 3), np.float32)
    top = [pics["input"], pics["gt_front"], pics["network_front"], pics["photo_front"]]
    bot = [blank, pics["gt_back"], pics["network_back"], pics["photo_back"]]
    return np.concatenate([np.concatenate(top, 1), np.concatenate(bot, 1)], 0)
