"""Second-order spherical-harmonic (SH9) lighting: projection of environment maps and
Lambertian shading, as pure NumPy functions.

Conventions
-----------
* Basis: the real SH of Ramamoorthi & Hanrahan (2001), order
  ``(Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22)`` evaluated on unit directions
  ``(x, y, z)`` of the **camera frame** (x right, y down, z forward; see ``phorhum_cli.camera``).
* ``sh9`` (9, 3) float holds the SH coefficients ``L_lm`` of the incident *radiance*, per
  colour channel (not the irradiance-convolved ones).
* Irradiance ``E(n) = sum_lm A_l L_lm Y_lm(n)`` with ``A = (pi, 2pi/3, pi/4)``.
* Shading ``s(n) = E(n) / pi``, so a white Lambertian surface under constant radiance ``L``
  gets ``s = L``; a shaded pixel is ``albedo * s`` (clipped to [0, 1]).
* Equirectangular maps (H, W, 3): row ``i`` is polar angle ``theta = pi (i + .5) / H`` from the
  map's up axis, column ``j`` is azimuth ``phi = 2 pi (j + .5) / W - pi``; the map's own frame
  is y-up with direction ``(sin t sin p, cos t, -sin t cos p)`` (column W/2 looks down -z).
  :func:`env_to_camera` holds the rotation from that frame to the camera frame.
"""
from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np

from phorhum_cli.errors import LightError

log = logging.getLogger(__name__)

SH_AL = np.array([math.pi, 2.0 * math.pi / 3.0, 2.0 * math.pi / 3.0, 2.0 * math.pi / 3.0,
                  math.pi / 4.0, math.pi / 4.0, math.pi / 4.0, math.pi / 4.0, math.pi / 4.0])
"""Lambertian convolution weight A_l of each of the 9 coefficients."""

HDRI_SUFFIXES = (".exr", ".hdr", ".png", ".jpg")


EXPOSURE_Q75_RANGE = (0.75, 1.2)
"""``synth`` exposes every example so that the 75th percentile of its shading's luminance over all
normals lands in this range (drawn uniformly) ..."""
EXPOSURE_PEAK_MAX = 1.7
"""... unless that would put the brightest normal's shading luminance above this (sunny maps)."""
LUMA = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luminance weights."""


def sh_basis(dirs: np.ndarray) -> np.ndarray:
    """Return the 9 real SH basis values of unit directions: (..., 3) -> (..., 9)."""
    x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
    return np.stack([
        np.full_like(x, 0.282095),
        0.488603 * y, 0.488603 * z, 0.488603 * x,
        1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3.0 * z * z - 1.0),
        1.092548 * x * z, 0.546274 * (x * x - y * y),
    ], axis=-1)


def irradiance(normals: np.ndarray, sh9: np.ndarray) -> np.ndarray:
    """Return Lambertian irradiance E(n): normals (..., 3) unit, sh9 (9, 3) -> (..., 3)."""
    return np.clip(sh_basis(normals) @ (SH_AL[:, None] * sh9), 0.0, None)


def shading(normals: np.ndarray, sh9: np.ndarray) -> np.ndarray:
    """Return the shading s(n) = E(n) / pi that multiplies albedo: (..., 3) -> (..., 3)."""
    return irradiance(normals, sh9) / math.pi


def load_envmap(path: str | os.PathLike) -> np.ndarray:
    """Read an equirectangular HDR map (.exr, .hdr; LDR .png/.jpg are linearised) as
    (H, W, 3) float32 RGB radiance."""
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 3 or img.shape[2] < 3:
        raise LightError(f"cannot read environment map {path}: not an RGB .exr/.hdr/.png image")
    img = img[..., :3][..., ::-1]  # BGR -> RGB
    if img.dtype == np.uint8:
        img = (img.astype(np.float32) / 255.0) ** 2.2
    img = np.nan_to_num(img.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    return np.ascontiguousarray(np.clip(img, 0.0, None))


def list_envmaps(folder: str | os.PathLike) -> list[Path]:
    """Return the environment maps in a folder, sorted by name."""
    return sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in HDRI_SUFFIXES)


def envmap_directions(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (H, W, 3) unit directions of an equirect map in its own y-up frame and (H, W)
    solid angle of each pixel."""
    theta = math.pi * (np.arange(height) + 0.5) / height
    phi = 2.0 * math.pi * (np.arange(width) + 0.5) / width - math.pi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(tt) * np.sin(pp), np.cos(tt), -np.sin(tt) * np.cos(pp)], axis=-1)
    d_omega = (2.0 * math.pi / width) * (math.pi / height) * np.sin(tt)
    return d, d_omega


def env_to_camera(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Return the (3, 3) rotation taking env-map directions (y up) to camera directions
    (y down): a yaw about the map's up axis, then small pitch/roll, then the flip y -> -y,
    z -> -z (so the map's up is the camera's -y)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    cp, sp = math.cos(pitch), math.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    cr, sr = math.cos(roll), math.sin(roll)
    rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    flip = np.diag([1.0, -1.0, -1.0])
    return flip @ rz @ rx @ ry


def project_envmap(env: np.ndarray, rotation: np.ndarray, size: tuple[int, int] = (64, 128)) -> np.ndarray:
    """Return the SH9 radiance coefficients (9, 3) of an equirect map seen in the camera frame.

    env : (H, W, 3) float radiance; rotation : (3, 3) env -> camera (:func:`env_to_camera`).
    The map is area-averaged to ``size`` first (energy preserving) to keep this cheap.
    """
    import cv2

    small = cv2.resize(env, (size[1], size[0]), interpolation=cv2.INTER_AREA).astype(np.float64)
    d, w = envmap_directions(*size)
    d_cam = d @ rotation.T  # (h, w, 3)
    basis = sh_basis(d_cam) * w[..., None]  # (h, w, 9)
    return np.einsum("hwk,hwc->kc", basis, small)


def render_background(env: np.ndarray, rotation: np.ndarray, ray_dirs: np.ndarray) -> np.ndarray:
    """Return the environment radiance seen along camera rays: ray_dirs (H, W, 3) -> (H, W, 3)."""
    import cv2

    d_env = ray_dirs @ rotation  # inverse rotation: R^T d, row-vector form
    theta = np.arccos(np.clip(d_env[..., 1], -1.0, 1.0))
    phi = np.arctan2(d_env[..., 0], -d_env[..., 2])
    h, w = env.shape[:2]
    map_x = ((phi + math.pi) / (2.0 * math.pi) * w - 0.5).astype(np.float32)
    map_y = (theta / math.pi * h - 0.5).astype(np.float32)
    return cv2.remap(env, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
