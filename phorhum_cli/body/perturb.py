"""Perturb a true body the way the fitter errs, so a body-conditioned network trained on
generated people is not surprised by the fitted bodies of real photos.

The errors are the fitter's, measured on generated people (``benchmarks/fit.py --json
eval/fit/results.json``; README "Body fit"): per fitted bone and axis the mean and standard
deviation of the rotation-vector error, and those of the phenotype values it fits. Height is
not perturbed: after depth normalisation (``field.body_sdf``) a fitted body's size error is
absorbed by its distance, both fitted and true bodies cover the same pixels. The global
rotation gets a small yaw error.
"""
from __future__ import annotations

import copy

import numpy as np

from .fit import FIT_BONES
from .params import BodyParams

BONE_BIAS: dict[str, tuple[float, float, float]] = {
    "spine03": (-0.018, -0.005, -0.007), "spine01": (-0.014, -0.005, 0.002),
    "neck01": (0.000, -0.001, 0.009), "head": (-0.027, -0.011, 0.001),
    "upperarm01.L": (0.040, 0.017, 0.008), "upperarm01.R": (0.030, 0.001, 0.009),
    "lowerarm01.L": (0.071, -0.016, -0.029), "lowerarm01.R": (0.095, 0.009, 0.017),
    "upperleg01.L": (-0.007, 0.043, 0.041), "upperleg01.R": (-0.015, -0.044, -0.041),
    "lowerleg01.L": (0.011, -0.043, 0.050), "lowerleg01.R": (0.004, 0.046, -0.039),
    "foot.L": (-0.011, 0.000, 0.030), "foot.R": (0.003, 0.006, -0.022)}
"""Radians, per axis, of the fitter's mean rotation-vector error (fit minus truth) per fitted
bone on the 60 generated fit-set people (``eval/fit/results.json``, fitter of 2026-12-22,
twenty-first session: keypoints the body hides down-weighted (``FitConfig.occluded_weight``); twentieth: fitted as a photo's full-height person is, with the detector's segmentation as
the silhouette, and in a dark scene the brightened crop's landmarks taken whole where they see the
legs better; nineteenth: a dark person's landmarks completed from the brightened crop; seventeenth:
the landmark model's matte refined; sixteenth: world-landmark
weights, the prior on depth-hidden swings and the face term; the shipped network trained with
the 2026-12-20 tables, whose upper arms erred 0.17-0.18 rad per axis against 0.11-0.16 now):
the elbows come out ~0.1 rad less bent than the truth about their hinge (x) axis."""

BONE_SIGMA: dict[str, tuple[float, float, float]] = {
    "spine03": (0.040, 0.032, 0.140), "spine01": (0.027, 0.031, 0.026),
    "neck01": (0.048, 0.040, 0.114), "head": (0.115, 0.074, 0.105),
    "upperarm01.L": (0.147, 0.115, 0.105), "upperarm01.R": (0.134, 0.106, 0.101),
    "lowerarm01.L": (0.256, 0.038, 0.057), "lowerarm01.R": (0.318, 0.042, 0.055),
    "upperleg01.L": (0.077, 0.055, 0.069), "upperleg01.R": (0.062, 0.051, 0.065),
    "lowerleg01.L": (0.073, 0.060, 0.084), "lowerleg01.R": (0.060, 0.053, 0.065),
    "foot.L": (0.083, 0.022, 0.046), "foot.R": (0.087, 0.024, 0.037)}
"""Radians, per axis, of the Gaussian added to each bone's rotation vector: the per-axis
standard deviation of the fitter's error on the same people. Per axis, because the fitter's
errors are: a lower arm errs about its hinge (0.24-0.33 rad) and barely off it (0.04-0.06, its
off-axis prior), the upper spine and neck most in their side bend (z). Until 2026-12-18 one
spread per bone (the mean over the axes, measured with an older fitter: arms 0.19-0.22) was
used; ``tests/body/test_perturb.py`` checks these tables against ``eval/fit/results.json``."""

PHENOTYPE_ERR: dict[str, tuple[float, float]] = {
    "gender": (0.047, 0.373), "muscle": (0.024, 0.175), "weight": (0.092, 0.175), "proportions": (-0.049, 0.161)}
"""(mean, standard deviation) of the fitter's phenotype error on the same people, added to the
true values (then clipped to [0, 1]); gender is barely determined by landmarks and a mask."""

YAW_SIGMA = 0.13
"""Radians of yaw error of the whole body about its vertical (the fitter's global rotation
error on the same people: median 6.3 deg over all three axes)."""


def perturb_body(params: BodyParams, rng: np.random.Generator, scale: float = 1.0) -> BodyParams:
    """A copy of ``params`` with fitter-like errors (bias plus Gaussian spread, both times
    ``scale``; 0: none)."""
    out = copy.deepcopy(params)
    if scale <= 0:
        return out
    for b in FIT_BONES:
        rv = np.asarray(out.bone_rotvecs.get(b, [0.0, 0.0, 0.0]), float)
        err = scale * (np.asarray(BONE_BIAS[b]) + rng.normal(0.0, 1.0, 3) * np.asarray(BONE_SIGMA[b]))
        out.bone_rotvecs[b] = (rv + err).tolist()
    for k, (mu, sd) in PHENOTYPE_ERR.items():
        err = scale * (mu + rng.normal(0.0, sd))
        out.phenotype[k] = float(np.clip(out.phenotype.get(k, 0.5) + err, 0.0, 1.0))
    a = float(rng.normal(0.0, YAW_SIGMA * scale))
    c, s_ = np.cos(a), np.sin(a)
    Ry = np.array([[c, 0, s_], [0, 1, 0], [-s_, 0, c]])
    # rotate about the body's own vertical through its placement, in the camera frame
    out.rotation = Ry @ np.asarray(out.rotation)
    return out
