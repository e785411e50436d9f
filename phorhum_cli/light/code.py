"""The illumination code l (paper §3.3, §4.2): estimate it from any photo, save and load it.

Light files are JSON: ``{"format": "phorhum-light/1", "code": [L floats], "sh9": 9x3 | null,
"sh9_rel_error": float | null, "sh9_convention": {...}, "exposure_gain": float | null,
"source": ..., "checkpoint": ..., "note": ...}``. ``code`` is the network's own l, meaningful
only to the shading network of the checkpoint that produced it. ``sh9`` is a least-squares fit
of that network's shading s(n, l) times the light's exposure gain (``exposure_gain``: what
relight and composite apply) by second-order spherical harmonics (:mod:`phorhum_cli.light.sh9`:
real orthonormal SH, coefficients of the shading itself, Y-up frame of the exported meshes),
for any renderer; ``sh9_rel_error`` says how much of s it misses. ``sh9`` is null only when the
writer had no network to fit (``save_light`` without ``sh9``).
"""
from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path

import numpy as np

from ..errors import InputImageError, LightError
from ..io.atomic import mkstemp
from ..io.jsonfile import read_json
from .sh9 import SH9_CONVENTION, fit_sh9

log = logging.getLogger(__name__)

LIGHT_FORMAT = "phorhum-light/1"


def scene_square(image_rgb: np.ndarray, size: int) -> np.ndarray:
    """The largest centred square of a scene photo, resized to (size, size, 3) uint8.

    Unlike a person crop this never pads: white padding would read as light to the encoder.
    """
    import cv2

    a = np.asarray(image_rgb)
    if a.ndim != 3 or a.shape[2] != 3 or min(a.shape[:2]) < 16:
        raise InputImageError(f"scene image has shape {a.shape}; need an RGB image of at least 16x16 pixels")
    h, w = a.shape[:2]
    s = min(h, w)
    y0, x0 = (h - s) // 2, (w - s) // 2
    sq = a[y0:y0 + s, x0:x0 + s]
    return cv2.resize(sq, (size, size), interpolation=cv2.INTER_AREA if s > size else cv2.INTER_LINEAR)


def estimate_light(model, image_rgb: np.ndarray, device="cpu", person: bool = False) -> np.ndarray:
    """Return the illumination code l (L,) float32 the encoder reads from ``image_rgb``.

    ``person``: the image is a person crop (padded white like reconstruction input); otherwise a
    scene photo (centre square, no detection).
    """
    import torch

    from ..io.images import square_resize

    size = model.cfg.image_size
    img = square_resize(image_rgb, size) if person else scene_square(image_rgb, size)
    x = torch.from_numpy(img).float().div(255.0).permute(2, 0, 1)[None].to(device)  # (1, 3, S, S)
    with torch.no_grad():
        code = model.to(device).eval().encode(x).code[0]
    return code.float().cpu().numpy()


def check_exposure(exposure: float | None) -> None:
    """LightError unless ``exposure`` is None (auto) or a positive finite factor."""
    if exposure is not None and not (math.isfinite(exposure) and exposure > 0.0):
        raise LightError(f"--exposure {exposure}: give auto or a positive number (e.g. 0.5 to halve the light)")


def exposure_gain(model, code: np.ndarray, device="cpu", n_dirs: int = 2000) -> float:
    """The factor (<= 1) that brings the shading s(n, code) of ``model`` into the exposure range of
    its training data, applied wherever a light is put onto a subject (``relight``, ``composite``).

    ``synth`` exposes every example so that its shading's luminance over all normals has its 75th
    percentile in ``EXPOSURE_Q75_RANGE`` and its peak at most ``EXPOSURE_PEAK_MAX``; the network has
    never seen a person lit more strongly. A scene photo without a person (a sunny sky, a lit
    room) is outside what the encoder learnt, and its code can shade 3-4x brighter than any
    training light (skimage_rocket: 75th percentile 3.8), which clips a light garment to white.
    The gain is min(1, upper end / 75th percentile, peak bound / peak) over ``n_dirs`` normals
    (a Fibonacci sphere); lights within the range, a dim one included, are left alone.
    """
    from ..render.sh import EXPOSURE_PEAK_MAX, EXPOSURE_Q75_RANGE, LUMA
    from .relight import shade_normals
    from .sh9 import fibonacci_sphere

    lum = shade_normals(model, fibonacci_sphere(n_dirs).astype(np.float32), code, device) @ np.asarray(LUMA, np.float32)
    q75, peak = float(np.percentile(lum, 75)), float(lum.max())
    return float(min(1.0, EXPOSURE_Q75_RANGE[1] / max(q75, 1e-6), EXPOSURE_PEAK_MAX / max(peak, 1e-6)))


def resolve_exposure(model, code: np.ndarray, exposure: float | None, device="cpu") -> tuple[float, dict]:
    """The factor on a light's shading and its record for relight.json / the group JSON:
    ``exposure`` as given, or :func:`exposure_gain` when it is None (auto, logged when it dims
    the light). -> (gain, {"gain", "mode"})."""
    check_exposure(exposure)
    gain = exposure_gain(model, code, device) if exposure is None else float(exposure)
    if exposure is None and gain < 1.0:
        log.info("the light is brighter than any the network was trained on; its shading is scaled "
                 "by %.2f into the training exposure range (pass --exposure to choose)", gain)
    return gain, {"gain": gain, "mode": "auto" if exposure is None else "given"}


def save_light(path: str | Path, code: np.ndarray, source: str | None = None,
               sh9: np.ndarray | None = None, checkpoint: str | None = None,
               sh9_rel_error: float | None = None, sh9_dirs: int | None = None,
               gain: float | None = None) -> Path:
    """Write a light file atomically; return its path.

    code : (L,) the network's illumination code. sh9 : (9, 3) SH coefficients from
    :func:`phorhum_cli.light.sh9.fit_sh9` (Y-up, shading convention) or None;
    ``sh9_rel_error`` and ``sh9_dirs`` (directions fitted over) come from the same fit;
    ``gain``: the exposure factor already in ``sh9`` (``exposure_gain``), recorded as such.
    """
    path = Path(path)
    rec = {"format": LIGHT_FORMAT, "code": [float(v) for v in np.asarray(code).ravel()],
           "sh9": None if sh9 is None else np.asarray(sh9, float).reshape(9, 3).tolist(),
           "sh9_rel_error": None if sh9_rel_error is None else float(sh9_rel_error),
           "sh9_convention": None if sh9 is None else {**SH9_CONVENTION, "n_dirs": sh9_dirs},
           "exposure_gain": None if gain is None else float(gain),
           "source": source, "checkpoint": checkpoint,
           "note": ("code is only meaningful to the shading network of the same checkpoint; sh9 is "
                    "that network's shading s(n, code) times exposure_gain fitted by 9 real SH per "
                    "colour (see sh9_convention), usable by any renderer, to within sh9_rel_error"
                    if sh9 is not None else
                    "code is only meaningful to the shading network of the same checkpoint; sh9 is "
                    "null because no network was at hand to fit it (`phorhum light` fills it)")}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=".json", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(rec, fh, indent=1)
    os.replace(tmp, path)
    return path


def save_fitted_light(path: str | Path, model, code: np.ndarray, device="cpu", source: str | None = None,
                      checkpoint: str | None = None, n_dirs: int = 10000,
                      gain: float | None = None) -> tuple[Path, float]:
    """Fit SH9 to ``model``'s shading under code (L,) and write both; return (path, rel_error).

    ``gain``: the exposure applied with this light (None: :func:`exposure_gain`); ``sh9`` is the
    shading times it, as relight and composite apply it (the fit is linear, so its relative
    error is the same)."""
    sh9, err = fit_sh9(model, code, n_dirs=n_dirs, device=device)
    gain = exposure_gain(model, code, device) if gain is None else float(gain)
    sh9 = sh9 * gain
    log.info("SH9 fit of the shading network: relative error %.4f over %d normals", err, n_dirs)
    return save_light(path, code, source=source, sh9=sh9, checkpoint=checkpoint,
                      sh9_rel_error=err, sh9_dirs=n_dirs, gain=gain), err


def load_light(path: str | Path, dim: int | None = None) -> np.ndarray:
    """Read a light file's code (L,) float32; LightError if it does not parse or has the wrong shape."""
    path = Path(path)
    rec = read_json(path, LightError, "light file", f"write one with `phorhum light IMAGE -o {path.name}`")
    code = rec.get("code") if isinstance(rec, dict) else rec
    try:
        arr = np.asarray(code, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros((0, 0))
    if arr.ndim != 1 or arr.size == 0:
        raise LightError(f"light file {path}: 'code' must be a flat list of numbers, got shape {arr.shape}")
    if dim is not None and arr.size != dim:
        raise LightError(f"light file {path}: code has {arr.size} values but the network expects {dim}; "
                         "use a light file written with the same checkpoint")
    if not np.all(np.isfinite(arr)) or any(isinstance(v, bool) for v in (code or [])):
        raise LightError(f"light file {path}: code has non-finite or non-numeric values")
    return arr.astype(np.float32)


def rotate_about_vertical(points: np.ndarray, angle_deg: float, center: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) points (or normals with center = 0) about the camera's vertical (y) axis."""
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return ((np.asarray(points, np.float64) - center) @ R.T + center).astype(np.float32)
