"""SH9 light: nine spherical-harmonics coefficients per colour that reproduce the shading
network s(n, l) of one illumination code, for renderers that do not run the network.

Convention (written into every light file as ``sh9_convention``)
----------------------------------------------------------------
* **Basis**: the real SH of :func:`phorhum_cli.render.sh.sh_basis` (the data generator's),
  order ``(Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22)`` =
  ``0.282095, 0.488603 y, 0.488603 z, 0.488603 x, 1.092548 xy, 1.092548 yz,
  0.315392 (3z^2 - 1), 1.092548 xz, 0.546274 (x^2 - y^2)`` on unit normals ``(x, y, z)``.
* **Normalisation**: orthonormal real SH (Ramamoorthi & Hanrahan's constants), and the
  coefficients are those of the *shading itself*: ``s(n) = sum_k c_k Y_k(n)`` per RGB channel,
  with no Lambertian convolution or 1/pi left to apply (:func:`eval_sh9`). They are not
  radiance coefficients; those, as :mod:`phorhum_cli.render.sh` holds them, are
  ``L_k = pi c_k / A_l`` with ``A = (pi, 2pi/3, pi/4)``. The network's output is ReLU-clipped;
  the fit is not, so clip at 0 when shading.
* **Frame**: Y-up, the frame of the exported meshes (:func:`phorhum_cli.io.meshes.camera_to_upright`):
  x = image right, y = up, z = towards the camera, which looks along -z. The light is fixed to
  the photo's camera. Normals map as ``n_yup = diag(1, -1, -1) n_camera`` from the network's
  camera frame (x right, y down, z forward; :mod:`phorhum_cli.camera`).

The fit is least squares over an even (Fibonacci) set of directions, i.e. the projection of
s(., l) on the 9 functions; ``rel_error = ||S_fit - S|| / ||S||`` over those directions tells
how much of the network's shading nine coefficients cannot hold.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError
from ..render.sh import sh_basis

UPRIGHT_FROM_CAMERA = np.diag([1.0, -1.0, -1.0])
"""(3, 3) rotation taking camera-frame directions to the Y-up export frame (its own inverse)."""

SH9_CONVENTION = {
    "basis": "real SH Y_k(x, y, z), k = 0..8 = Y00, Y1-1, Y10, Y11, Y2-2, Y2-1, Y20, Y21, Y22 = "
             "0.282095, 0.488603 y, 0.488603 z, 0.488603 x, 1.092548 xy, 1.092548 yz, "
             "0.315392 (3z^2 - 1), 1.092548 xz, 0.546274 (x^2 - y^2) (phorhum_cli.render.sh.sh_basis)",
    "normalisation": "orthonormal real SH; coefficients of the shading itself: shading(n) = "
                     "sum_k sh9[k] Y_k(n) per RGB channel (no convolution or 1/pi to apply; clip at 0). "
                     "Radiance coefficients in phorhum_cli.render.sh's convention: L_k = pi sh9[k] / A_l, "
                     "A = (pi, 2pi/3, pi/4)",
    "layout": "sh9[k][c]: 9 rows (basis k), 3 columns (R, G, B)",
    "frame": "Y-up like the exported meshes: x = image right, y = up, z = towards the camera; the "
             "camera looks along -z and the light is fixed to it. n_yup = diag(1, -1, -1) n_camera "
             "(camera frame: x right, y down, z forward)",
    "fit": "least squares over n_dirs Fibonacci-sphere normals; rel_error = ||S_fit - S|| / ||S|| "
           "(Frobenius over directions and RGB) against the network's shading s(n, l)",
}


def fibonacci_sphere(n: int) -> np.ndarray:
    """Return (n, 3) float64 unit directions spread evenly over the sphere (golden-angle spiral)."""
    if n < 9:
        raise ConfigError(f"n_dirs = {n}: an SH9 fit needs at least 9 directions; use ~10000")
    i = np.arange(n) + 0.5
    y = 1.0 - 2.0 * i / n  # equal-area bands
    r = np.sqrt(1.0 - y * y)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=-1)


def eval_sh9(coeffs: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Return the SH9 shading sum_k c_k Y_k(n), unclipped: coeffs (9, 3), normals (..., 3)
    unit, Y-up -> (..., 3)."""
    return sh_basis(np.asarray(normals, np.float64)) @ np.asarray(coeffs, np.float64).reshape(9, 3)


def fit_sh9(model, code: np.ndarray, n_dirs: int = 10000, device="cpu") -> tuple[np.ndarray, float]:
    """Return (coeffs (9, 3) float64, rel_error): the SH9 light, in the Y-up frame, closest in
    least squares to the shading s(n, l) of ``model`` for code (L,) over ``n_dirs`` normals."""
    from .relight import shade_normals

    n_up = fibonacci_sphere(n_dirs)  # (N, 3)
    n_cam = n_up @ UPRIGHT_FROM_CAMERA.T  # (N, 3): the network reads camera-frame normals
    s = shade_normals(model, n_cam.astype(np.float32), code, device).astype(np.float64)  # (N, 3)
    basis = sh_basis(n_up)  # (N, 9)
    coeffs, *_ = np.linalg.lstsq(basis, s, rcond=None)  # (9, 3)
    norm = float(np.linalg.norm(s))
    resid = float(np.linalg.norm(basis @ coeffs - s))
    return coeffs, (resid / norm if norm > 0.0 else 0.0)
