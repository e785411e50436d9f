"""``phorhum fit`` in the core: photo -> crop -> landmarks -> fitted body -> result files.

Writes, per image, ``DIR/<stem>/``: ``body.json`` (``phorhum-body/1`` with the fit's
diagnostics), ``body.glb`` (the posed Anny mesh, Y-up standing on y = 0 like reconstruct's
meshes) and ``body_overlay.png`` (the crop with the fitted silhouette and keypoints). When
``DIR/<stem>/`` already holds a reconstruction of the same photo (``result.json``), the body
files are added to it and ``body.glb`` uses that result's upright transform, so body and
reconstruction overlay exactly.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OutputError
from .fit import FitConfig, FitResult, fit_body
from .landmarks import Landmarks, calibrate, detect_landmarks
from .model import KEYPOINTS, AnnyBody, get_body

log = logging.getLogger(__name__)

BODY_FILES = ("body.json", "body.glb", "body_overlay.png")


@dataclass
class PhotoFit:
    """A body fitted to one photo."""

    fit: FitResult
    landmarks: Landmarks
    crop: np.ndarray
    """(S, S, 3) uint8: the training-framed crop the body lives in."""
    crop_info: dict
    """Box and transform of the crop in the photo (as in ``phorhum detect``)."""
    seconds: dict
    """Wall time of landmarks and fit."""


def fit_crop(body: AnnyBody, crop_rgb: np.ndarray, mask: np.ndarray | None = None, name: str = "image",
             cfg: FitConfig = FitConfig(), progress=None, transform: dict | None = None,
             image_shape: tuple[int, ...] | None = None, detected=None) -> tuple[FitResult, Landmarks, float]:
    """Fit a body to a training-framed square crop; returns (fit, landmarks, landmark seconds).

    ``detected``: a ``body.detection.Detected`` for this crop; its landmarks are used instead of
    running MediaPipe here when it has them and found them with ``cfg``'s landmark settings.

    Landmarks the photo cannot show are not fitted (:func:`drop_unseen`): with the crop's
    ``transform`` (``detect``'s) and the original photo's ``image_shape``, those outside the photo
    (in the crop's padding), and always those of parts :func:`unseen_parts` finds missing."""
    t0 = time.perf_counter()
    if (detected is not None and detected.landmarks is not None and detected.flip == cfg.landmark_flip
            and detected.brighten_below == cfg.landmark_brighten):
        raw, t_lm = detected.landmarks, detected.landmark_seconds
    else:
        raw = detect_landmarks(crop_rgb, name, flip=cfg.landmark_flip, brighten_below=cfg.landmark_brighten)
        t_lm = time.perf_counter() - t0
    lm = calibrate(raw, scale=cfg.landmark_calibration)
    lm = drop_unseen(lm, transform, image_shape, cfg.min_visibility)
    if mask is None and lm.mask is not None:  # the landmark model's own, refined as detect refines its matte
        from ..detect.matte import refine_matte

        mask = refine_matte(crop_rgb, lm.mask)
    if mask is not None and transform is not None and image_shape is not None:
        # beyond the photo's edge the mask is empty because nothing was photographed there, not
        # because the person is not there: the silhouette term must not pull the body in from it
        # (it folded a portrait's unseen forearms up into the photo, forward in depth)
        mask = np.maximum(np.asarray(mask, np.float32), outside_photo_map(transform, image_shape, mask.shape[0]))
    return fit_body(body, lm, mask, cfg, progress), lm, t_lm


def outside_photo_map(transform: dict, image_shape: tuple[int, ...], side: int) -> np.ndarray:
    """(side, side) float32: 1 where a pixel of the crop (at ``side`` px) maps outside the
    original photo of shape ``image_shape`` (the crop's padding), else 0; ``transform`` as in
    :func:`outside_photo`."""
    c = (np.arange(side, dtype=np.float64) + 0.5) * (float(transform.get("size", side)) / side)
    out = _beyond_photo(_crop_to_photo(np.stack([c, c], axis=1), transform), image_shape)  # (side, 2)
    return (out[:, 1, None] | out[None, :, 0]).astype(np.float32)  # row y, column x


def _crop_to_photo(px: np.ndarray, transform: dict) -> np.ndarray:
    """(N, 2) crop pixels (at the crop's ``transform["size"]``) -> original photo pixels."""
    return (px - np.asarray(transform["offset"], np.float64)) / float(transform["scale"])


def _beyond_photo(orig: np.ndarray, image_shape: tuple[int, ...]) -> np.ndarray:
    """(N, 2) bool per coordinate: x / y of photo pixels ``orig`` outside the photo."""
    h, w = image_shape[:2]
    return (orig < 0) | (orig > np.array([w - 1, h - 1], np.float64))


def drop_unseen(lm: Landmarks, transform: dict | None = None, image_shape: tuple[int, ...] | None = None,
                min_visibility: float = FitConfig.min_visibility) -> Landmarks:
    """``lm`` with the landmarks the photo cannot show set unseen (visibility 0): those outside the
    photo (with ``transform`` and ``image_shape``, :func:`outside_photo`) and those of the parts
    :func:`unseen_parts` finds missing (the legs' landmarks below a portrait, which MediaPipe
    invents inside the torso), so the fit leaves them to its priors."""
    vis = lm.visibility.copy()
    if transform is not None and image_shape is not None:
        vis[outside_photo(lm, transform, image_shape)] = 0.0
    lm = dataclasses.replace(lm, visibility=vis)
    k = {n: i for i, n in enumerate(KEYPOINTS)}
    for part in unseen_parts(lm, min_visibility):
        names = _PART_KEYPOINTS["feet"] + ("left_small_toe", "right_small_toe")
        names += _PART_KEYPOINTS["legs"] if part == "legs" else ()
        vis = vis.copy()
        vis[[k[n] for n in names]] = 0.0
        lm = dataclasses.replace(lm, visibility=vis)
    return lm


def outside_photo(lm: Landmarks, transform: dict, image_shape: tuple[int, ...]) -> np.ndarray:
    """(K,) bool: the landmarks whose crop position maps outside the original photo.

    ``transform``: original pixel (x, y) -> crop pixel ``(x * scale + offset[0], y * scale +
    offset[1])`` at crop side ``size``; ``image_shape``: the original photo's (H, W, ...)."""
    px = lm.pixels() * (float(transform.get("size", lm.size)) / lm.size)
    return _beyond_photo(_crop_to_photo(px, transform), image_shape).any(axis=1)


_PART_KEYPOINTS = {"legs": ("left_knee", "right_knee"),
                   "feet": ("left_ankle", "right_ankle", "left_heel", "right_heel", "left_big_toe", "right_big_toe")}
_PART_BELOW_HIPS = {"legs": 0.35, "feet": 0.8}
"""How far below the hips (torso lengths along the torso axis) a seen landmark of the part must lie
for the photo to show it. A standing person's knees lie 0.75-0.9 torso lengths below the hips and
the ankles 1.5-1.7; below a portrait MediaPipe still reports knees and ankles, at visibility up
to 0.9, squeezed between the hips and the chest (matplotlib_grace_hopper: knees 0.1 torso lengths
below the hips; skimage_astronaut: above them)."""


def unseen_parts(lm: Landmarks, min_visibility: float = FitConfig.min_visibility) -> list[str]:
    """Parts of the body the photo does not show: ``["legs"]`` when no knee is seen (visibility
    ``min_visibility`` or more, inside the photo, and where a knee can be: ``_PART_BELOW_HIPS``) —
    a portrait, a half-body photo —, ``["feet"]`` when knees are but no ankle, heel or toe is (feet
    cut off by the frame); ``[]`` for a full-body photo. The fit still gives those parts a pose (the
    pose prior's), but nothing in the photo placed them (:func:`drop_unseen` keeps them out of
    the fit)."""
    k = {n: i for i, n in enumerate(KEYPOINTS)}
    vis, px = lm.visibility, lm.pixels()
    hips = [k["left_hip"], k["right_hip"]]
    shoulders = [k["left_shoulder"], k["right_shoulder"]]
    if not (vis[hips] >= min_visibility).all():
        return ["legs"]
    below = None
    if (vis[shoulders] >= min_visibility).all():
        hip, sh = px[hips].mean(0), px[shoulders].mean(0)
        torso = float(np.linalg.norm(hip - sh))
        if torso > 1e-6:
            axis = (hip - sh) / torso
            below = ((px - hip) @ axis) / torso  # (K,) torso lengths below the hip midpoint
    for part in ("legs", "feet"):
        idx = [k[n] for n in _PART_KEYPOINTS[part]]
        ok = vis[idx] >= min_visibility
        if below is not None:
            ok &= below[idx] >= _PART_BELOW_HIPS[part]
        if not ok.any():
            return [part]
    return []


def fit_photo(image_rgb: np.ndarray, name: str = "image", device="cpu", cfg: FitConfig = FitConfig(),
              progress=None, matte: bool = True, detected=None) -> PhotoFit:
    """Detect the person in a photo, crop it like ``reconstruct`` does and fit the body.

    ``matte``: crop it as ``reconstruct`` does for the shipped model (``input_matte``), so both
    commands fit the same body: the landmarks of a partial person (a portrait) are then found on
    the crop whitened by the detector's segmentation — unmatted, a portrait's padding and
    background misled MediaPipe on matplotlib_grace_hopper: hips in the chest, the legs fitted in
    a split —, those of a full-height person on the crop as photographed, which the whitening
    cost 20 mm on generated side views (``CropResult.landmark_crop``). The detector's
    segmentation is the fit's silhouette either way.

    ``detected``: a ``body.detection.Detected`` of this photo (the early detection process):
    its crop and landmarks are used where they were made the same way, else detection runs here."""
    from ..detect import crop_person

    t0 = time.perf_counter()
    if detected is not None and (detected.matte != matte or tuple(detected.image_shape) != tuple(image_rgb.shape)):
        detected = None
    if detected is not None:
        res, t_det = detected.crop, detected.detect_seconds
    else:
        res = crop_person(image_rgb, name=name, size=512, matte=matte)
        t_det = time.perf_counter() - t0
    body = get_body(device)
    fit, lm, t_lm = fit_crop(body, res.landmark_crop(), res.mask, name, cfg, progress, res.transform, image_rgb.shape,
                             detected=detected)
    info = {"box": [float(v) for v in res.box], "transform": res.transform}
    return PhotoFit(fit=fit, landmarks=lm, crop=res.crop, crop_info=info,
                    seconds={"detect": t_det, "landmarks": t_lm, "fit": fit.seconds})


def body_record(pf: PhotoFit, image: str) -> dict:
    """The ``body.json`` record: the body's parameters and the fit's diagnostics."""
    f = pf.fit
    rec = f.params.to_json()
    rec.update({
        "image": image, "crop": pf.crop_info, "fitted_bones": list(f.params.bone_rotvecs),
        "energies": {k: round(v, 6) for k, v in f.energies.items()},
        "keypoint_residuals_px": f.residuals_px, "mean_keypoint_residual_px": round(f.mean_residual_px, 3),
        "converged": f.converged, "facing": f.facing, "labels_swapped": f.labels_swapped,
        "hypotheses": f.hypotheses,
        "landmarks_brightened": bool(getattr(pf.landmarks, "brightened", False)),
        "fit_seconds": {k: round(v, 3) for k, v in pf.seconds.items()},
        "note": "residuals are in pixels of the 512x512 crop; energies as minimised (weighted)",
    })
    return rec


def overlay_image(body: AnnyBody, pf: PhotoFit) -> np.ndarray:
    """(S, S, 3) uint8: the crop with the fitted body's silhouette (blue, outlined), MediaPipe's
    landmarks (green) and the body's keypoints (red) drawn over it."""
    import cv2

    from .. import camera

    from ..render.mesh_render import render_mesh

    S = pf.crop.shape[0]
    v = body.mesh(pf.fit.params)
    _, hit = render_mesh(v, body.faces, np.ones((len(v), 1), np.float32), S, S)  # Embree silhouette
    sil = hit.astype(np.uint8) * 255
    out = pf.crop.astype(np.float32)
    a = (sil > 0)[..., None] * 0.45
    out = out * (1 - a) + np.array([60, 120, 255], np.float32) * a
    out = out.astype(np.uint8)
    contours, _ = cv2.findContours(sil, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (30, 60, 200), 1, cv2.LINE_AA)
    kp = camera.project_np(body.keypoints(pf.fit.params))
    lm = pf.landmarks.swapped() if pf.fit.labels_swapped else pf.landmarks
    r = max(2, S // 170)
    for k in range(len(KEYPOINTS)):
        if lm.visibility[k] > 0.5:
            p = tuple(int(x) for x in (lm.ndc[k] + 1) * 0.5 * S)
            q = tuple(int(x) for x in (kp[k] + 1) * 0.5 * S)
            cv2.line(out, p, q, (255, 255, 0), 1, cv2.LINE_AA)
            cv2.circle(out, p, r, (0, 200, 0), -1, cv2.LINE_AA)
            cv2.circle(out, q, r, (230, 0, 0), -1, cv2.LINE_AA)
    return out


def depth_scale(params) -> float:
    """The scale about the camera centre that puts a fitted body at camera.SUBJECT_DISTANCE
    (body.json's ``glb_depth_scale`` with ``depth_normalise``); 1 for a body nearer than 0.5 m."""
    from .. import camera

    z = float(np.asarray(params.translation)[2])
    return camera.SUBJECT_DISTANCE / z if z > 0.5 else 1.0


def write_body_files(folder: Path, body: AnnyBody, pf: PhotoFit, image: str, offset: np.ndarray | None,
                     depth_normalise: bool = False) -> None:
    """Write the three body files into ``folder`` (which exists).

    ``offset``: the upright offset of a reconstruction in the same folder (body.glb then
    overlays its meshes); ``depth_normalise``: scale the body about the camera centre to
    camera.SUBJECT_DISTANCE, the frame every reconstruction is in ("as if at 2.8 m").
    """
    from .. import camera
    from ..io.images import save_png
    from ..io.meshes import camera_to_upright, write_mesh

    v = body.mesh(pf.fit.params)
    scale = depth_scale(pf.fit.params) if depth_normalise else 1.0
    v = v * scale
    if offset is None:
        up, offset = camera_to_upright(v)
    else:
        up = (v * np.array([1.0, -1.0, -1.0]) + np.asarray(offset)).astype(np.float32)
    skin = np.tile(np.array([[0.80, 0.62, 0.52]]), (len(v), 1))
    write_mesh(folder / "body.glb", up, body.faces, skin)
    save_png(folder / "body_overlay.png", overlay_image(body, pf))
    rec = body_record(pf, image)
    rec["upright_offset"] = [float(x) for x in offset]
    rec["glb_depth_scale"] = scale
    rec["upright_note"] = ("body.glb is Y-up: upright = diag(1,-1,-1) @ (glb_depth_scale * camera) + upright_offset; "
                           "glb_depth_scale puts the body at 2.8 m like the reconstruction it sits in")
    _write_json(folder / "body.json", rec)


def _write_json(path: Path, rec: dict) -> None:
    from ..io.atomic import mkstemp

    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=".json", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(rec, fh, indent=1)
    os.replace(tmp, path)


def save_fit(out_root: Path, stem: str, body: AnnyBody, pf: PhotoFit, image: str, overwrite: bool = False) -> Path:
    """Write the fit into ``out_root/<stem>/`` (see the module docstring); return the folder."""
    from ..io.atomic import staged_dir

    target = Path(out_root) / stem
    result_json = target / "result.json"
    if target.is_dir() and result_json.exists():
        if (target / "body.json").exists() and not overwrite:
            raise OutputError(f"{target / 'body.json'} already exists; pass --overwrite to replace it")
        try:
            offset = np.asarray(json.loads(result_json.read_text())["upright_offset"], float).reshape(3)
        except (ValueError, KeyError, TypeError):
            offset = None
        # stage the three files in a hidden folder inside the result, then move them in
        import shutil

        from ..io.atomic import mkdtemp

        tmp = Path(mkdtemp(prefix=".body.", dir=target))
        try:
            write_body_files(tmp, body, pf, image, offset, depth_normalise=True)
            for name in BODY_FILES:
                os.replace(tmp / name, target / name)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return target
    if target.exists() and not overwrite:
        raise OutputError(f"{target} already exists; pass --overwrite to replace it or choose another --out")
    with staged_dir(target) as tmp:
        write_body_files(tmp, body, pf, image, None)
    return target
