"""Perturb a true body the way the fitter errs, so a body-conditioned network trained on
generated people is not surprised by the fitted bodies of real photos.

The spreads are the fitter's errors measured on generated people (``benchmarks/fit.py
--json``; README "Body fit"): per fitted bone the standard deviation of the rotation-vector
error, and of the phenotype values it fits. Height is not perturbed: after depth normalisation
(``field.body_sdf``) a fitted body's size error is absorbed by its distance, both fitted and
true bodies cover the same pixels. The global rotation gets a small yaw error.
"""
from __future__ import annotations

import copy

import numpy as np

from .fit import FIT_BONES
from .params import BodyParams

BONE_SIGMA: dict[str, float] = {
    "spine03": 0.10, "spine01": 0.05, "neck01": 0.09, "head": 0.13,
    "upperarm01.L": 0.20, "upperarm01.R": 0.19, "lowerarm01.L": 0.21, "lowerarm01.R": 0.22,
    "upperleg01.L": 0.16, "upperleg01.R": 0.12, "lowerleg01.L": 0.12, "lowerleg01.R": 0.11,
    "foot.L": 0.09, "foot.R": 0.09}
"""Radians, per axis, of the Gaussian added to each bone's rotation vector: the fitter's error
spread (mean over the three axes of the per-axis standard deviation) on 60 generated test
people (`benchmarks/fit.py`, 2026-12-14), measured with the fitter before its balance prior and
with world landmarks at weight 0.3; today's fitter errs a little less (PA-MPJPE 55 vs 60 mm)."""

PHENOTYPE_SIGMA: dict[str, float] = {"gender": 0.38, "muscle": 0.17, "weight": 0.17, "proportions": 0.16}
"""Gaussian noise added to phenotype values (then clipped to [0, 1]): the fitter's error
spread on the same people (gender is barely determined by landmarks and a mask)."""

YAW_SIGMA = 0.13
"""Radians of yaw error of the whole body about its vertical (the fitter's global rotation
error: median 7.5 deg, mean 9 deg on the same people)."""


def perturb_body(params: BodyParams, rng: np.random.Generator, scale: float = 1.0) -> BodyParams:
    """A copy of ``params`` with fitter-like errors; ``scale`` multiplies every spread (0: none)."""
    out = copy.deepcopy(params)
    if scale <= 0:
        return out
    for b in FIT_BONES:
        rv = np.asarray(out.bone_rotvecs.get(b, [0.0, 0.0, 0.0]), float)
        out.bone_rotvecs[b] = (rv + rng.normal(0.0, BONE_SIGMA[b] * scale, 3)).tolist()
    for k, s in PHENOTYPE_SIGMA.items():
        out.phenotype[k] = float(np.clip(out.phenotype.get(k, 0.5) + rng.normal(0.0, s * scale), 0.0, 1.0))
    a = float(rng.normal(0.0, YAW_SIGMA * scale))
    c, s_ = np.cos(a), np.sin(a)
    Ry = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    # rotate about the body's own vertical through its placement, in the camera frame
    out.rotation = Ry @ np.asarray(out.rotation)
    return out
