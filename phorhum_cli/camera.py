"""THE perspective camera of phorhum: one definition used by synth, training and inference.

Conventions (OpenCV-style, world frame == camera frame):
  * the camera sits at the origin and looks down +z; x points right, y points down;
  * a point (x, y, z) projects to normalised device coordinates
        u = FOCAL * x / z,  v = FOCAL * y / z,   u, v in [-1, 1] across the image,
    where u = -1 is the left edge of the leftmost pixel and u = +1 the right edge of the
    rightmost one (``align_corners=False`` in ``torch.nn.functional.grid_sample``);
  * pixel (i = row, j = column) of an H x W image has its centre at
        u = (2 j + 1) / W - 1,  v = (2 i + 1) / H - 1.

The focal length is fixed (the paper's "projective camera with fixed focal length"), so a
photo is made to match it by cropping: the person stands about SUBJECT_DISTANCE metres away
and fills about SUBJECT_HEIGHT_FRACTION of the image height (see ``phorhum_cli.detect``).
"""
from __future__ import annotations

import math

import numpy as np

# torch is not imported here: detection reads this module's constants, and keeping it free of
# torch's ~1.7 s import lets a photo's detection start before torch is loaded (the functions
# below take tensors and use their methods; ``ray_directions_ndc`` imports torch itself).

FOCAL: float = 2.5
"""Focal length in NDC units (half-image = 1). Vertical field of view 2*atan(1/FOCAL) = 43.6 deg."""

SUBJECT_DISTANCE: float = 2.8
"""Nominal distance (m) from the camera to the subject's vertical axis."""

SUBJECT_HEIGHT_FRACTION: float = 0.8
"""Nominal share of the image height a standing person's bounding box covers."""

BOX_CENTER: tuple[float, float, float] = (0.0, 0.0, SUBJECT_DISTANCE)
"""Centre (m) of the reconstruction volume, in camera coordinates."""

BOX_HALF: tuple[float, float, float] = (1.0, 1.1, 1.0)
"""Half extent (m) of the reconstruction volume along x, y, z. Uniform training samples, the
octree and the sphere tracer all live inside this box."""

FOV_Y_DEG: float = math.degrees(2.0 * math.atan(1.0 / FOCAL))


def box_bounds() -> np.ndarray:
    """Return the reconstruction volume as (2, 3) float array [[xmin, ymin, zmin], [xmax, ...]]."""
    c = np.asarray(BOX_CENTER, dtype=np.float64)
    h = np.asarray(BOX_HALF, dtype=np.float64)
    return np.stack([c - h, c + h])


def project(points: torch.Tensor) -> torch.Tensor:
    """Project camera-space points to NDC.

    points : (..., 3) float  ->  (..., 2) float, (u, v) in [-1, 1] inside the image.
    """
    z = points[..., 2:3].clamp(min=1e-6)
    return FOCAL * points[..., :2] / z


def project_np(points: np.ndarray) -> np.ndarray:
    """NumPy twin of :func:`project`: (..., 3) -> (..., 2)."""
    z = np.maximum(points[..., 2:3], 1e-6)
    return FOCAL * points[..., :2] / z


def pixel_ndc(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Return NDC (u, v) of every pixel centre, each of shape (H, W)."""
    u = (2.0 * np.arange(width) + 1.0) / width - 1.0
    v = (2.0 * np.arange(height) + 1.0) / height - 1.0
    uu, vv = np.meshgrid(u, v)
    return uu, vv


def ray_directions(height: int, width: int) -> np.ndarray:
    """Return unit ray directions through every pixel centre: (H, W, 3) float64.

    The ray of pixel (i, j) is o + t * d with o = 0 (the camera centre).
    """
    uu, vv = pixel_ndc(height, width)
    d = np.stack([uu / FOCAL, vv / FOCAL, np.ones_like(uu)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def ray_directions_ndc(uv: torch.Tensor) -> torch.Tensor:
    """Unit ray directions through NDC positions: (..., 2) -> (..., 3)."""
    import torch

    d = torch.cat([uv / FOCAL, torch.ones_like(uv[..., :1])], dim=-1)
    return d / d.norm(dim=-1, keepdim=True)


def normalise_points(points: torch.Tensor) -> torch.Tensor:
    """Map camera-space points into the unit box [-1, 1]^3 of the reconstruction volume.

    points : (..., 3) -> (..., 3). Used as input of the positional encoding.
    """
    c = points.new_tensor(BOX_CENTER)
    h = points.new_tensor(BOX_HALF)
    return (points - c) / h
