"""Score the body fit on generated examples, whose true bodies are known.

Each example's image goes through the same path as a photo's crop (MediaPipe landmarks and
segmentation on the 512² crop, then the fit); the result is compared with ``meta["body"]``:
MPJPE and PA-MPJPE of Anny's 23 keypoints (mm), volume IoU of the fitted body against the
true one (as placed; scaled about the camera centre to the true mean depth, the one thing a
single photo cannot tell: a person twice as tall twice as far looks the same; and after a
similarity alignment of corresponding vertices, like PA-MPJPE), 2D keypoint error against the true projected keypoints
(pixels of the 512² crop), and whether the facing was right; split by view (front / side /
back, from the true facing).
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from ..errors import NoPersonError
from . import metrics as M
from .fit import FitConfig
from .model import AnnyBody
from .params import body_of_example
from .photo import fit_crop

log = logging.getLogger(__name__)

CROP = 512


MATTES = ("none", "detector")
"""The silhouette ``evaluate_example`` fits a generated picture's body to: the landmark model's own
segmentation (``none``) or the detector's refined one (``detector``: what ``phorhum fit`` and
``reconstruct`` do for a photo of a full-height person, whose landmarks are found on the crop as
photographed, ``detect.crop.CropResult.landmark_crop``; every generated person is full height)."""


def evaluate_example(body: AnnyBody, ex: dict, cfg: FitConfig = FitConfig(), iou_points: int = 100_000,
                     matte: str = "none") -> dict:
    """Fit one generated example and score it; a dict of numbers (``failed`` if no landmarks).
    ``matte``: one of :data:`MATTES`."""
    import cv2

    if matte not in MATTES:
        raise ValueError(f"matte {matte!r} must be one of {', '.join(MATTES)}")
    meta = ex["meta"]
    true = body_of_example(meta)
    img = cv2.resize(ex["image"], (CROP, CROP), interpolation=cv2.INTER_LINEAR)
    view = M.view_class(true.rotation, true.translation)
    row = {"index": int(meta["index"]), "view": view}
    t0 = time.perf_counter()
    mask = None
    if matte == "detector":
        from ..detect.people import detector_matte

        mask = detector_matte(img, CROP)
        if mask is None:
            row.update(failed=True, reason="the detector finds nobody")
            return row
    try:
        fit, lm, t_lm = fit_crop(body, img, mask, f"example {meta['index']}", cfg)
    except NoPersonError as exc:
        row.update(failed=True, reason=str(exc))
        return row
    row["seconds"] = time.perf_counter() - t0
    kt, kf = body.keypoints(true), body.keypoints(fit.params)
    vt, vf = body.mesh(true), body.mesh(fit.params)
    ft = true.rotation @ np.array([0.0, -1.0, 0.0])
    ff = fit.params.rotation @ np.array([0.0, -1.0, 0.0])
    row.update(failed=False,
               mpjpe_mm=1000 * M.mpjpe(kf, kt), pa_mpjpe_mm=1000 * M.pa_mpjpe(kf, kt),
               iou=M.body_iou(vf, vt, body.faces, iou_points), iou_depth=M.body_iou(vf, vt, body.faces, iou_points, align="depth"),
               iou_pa=M.body_iou(vf, vt, body.faces, iou_points, align="procrustes"),
               kp2d_px=M.keypoint_error_px(kf, kt, CROP), depth_err_m=float(abs(vf.mean(0)[2] - vt.mean(0)[2])),
               facing_ok=bool(float(ft[[0, 2]] @ ff[[0, 2]]) > 0), converged=fit.converged,
               labels_swapped=fit.labels_swapped)
    # the fitter's errors in its own parameters: what a model trained on perturbed true bodies
    # must be robust to (the body-conditioned field samples its perturbations from these)
    from .fit import FIT_BONES

    row["bone_rotvec_err"] = {b: (np.asarray(fit.params.bone_rotvecs.get(b, [0.0] * 3))
                                  - np.asarray(true.bone_rotvecs.get(b, [0.0] * 3))).round(4).tolist() for b in FIT_BONES}
    row["phenotype_err"] = {k: round(fit.params.phenotype[k] - true.phenotype.get(k, 0.5), 4) for k in fit.params.phenotype}
    dR = fit.params.rotation @ np.asarray(true.rotation).T
    row["rotation_err_deg"] = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    row["translation_err_m"] = (np.asarray(fit.params.translation) - np.asarray(true.translation)).round(4).tolist()
    return row


def summarise(rows: list[dict]) -> dict[str, dict]:
    """Mean of every metric per view class and over all ('all'); counts and failures."""
    keys = ("mpjpe_mm", "pa_mpjpe_mm", "iou", "iou_depth", "iou_pa", "kp2d_px", "depth_err_m", "seconds")
    out = {}
    for cls in ("front", "side", "back", "all"):
        sel = [r for r in rows if cls == "all" or r["view"] == cls]
        ok = [r for r in sel if not r["failed"]]
        s = {"n": len(sel), "failed": len(sel) - len(ok)}
        for k in keys:
            s[k] = float(np.mean([r[k] for r in ok])) if ok else float("nan")
        s["facing_ok"] = float(np.mean([r["facing_ok"] for r in ok])) if ok else float("nan")
        s["converged"] = float(np.mean([r["converged"] for r in ok])) if ok else float("nan")
        out[cls] = s
    return out


def evaluate_dataset(body: AnnyBody, data_dir: str | Path, stride: int = 1, limit: int | None = None,
                     cfg: FitConfig = FitConfig(), progress=None, matte: str = "none") -> list[dict]:
    """Fit every ``stride``-th example of a generated dataset; per-example rows (``matte``: as
    :func:`evaluate_example`)."""
    from ..synth.dataset import load_example

    files = sorted(Path(data_dir).glob("shard-*/ex-*.npz"))[::stride]
    if limit is not None:
        files = files[:limit]
    rows = []
    for i, f in enumerate(files):
        rows.append(evaluate_example(body, load_example(f), cfg, matte=matte))
        if progress is not None:
            progress("fit-eval", i + 1, len(files))
    return rows
