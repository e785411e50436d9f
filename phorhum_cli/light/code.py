"""The illumination code l (paper §3.3, §4.2): estimate it from any photo, save and load it.

Light files are JSON: ``{"format": "phorhum-light/1", "code": [L floats], "sh9": null | 9x3,
"source": ...}``. ``sh9`` stays null: the network has no spherical-harmonics head, so l is only
meaningful to the shading network of the checkpoint that produced it.
"""
from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputImageError, LightError
from ..io.jsonfile import read_json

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


def save_light(path: str | Path, code: np.ndarray, source: str | None = None,
               sh9: np.ndarray | None = None, checkpoint: str | None = None) -> Path:
    """Write a light file atomically; return its path."""
    path = Path(path)
    rec = {"format": LIGHT_FORMAT, "code": [float(v) for v in np.asarray(code).ravel()],
           "sh9": None if sh9 is None else np.asarray(sh9, float).reshape(9, 3).tolist(),
           "source": source, "checkpoint": checkpoint,
           "note": "sh9 is null: this network has no spherical-harmonics head; the code is only "
                   "meaningful to the shading network of the same checkpoint"}
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".json", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(rec, fh, indent=1)
    os.replace(tmp, path)
    return path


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
