"""The training perturbation errs like the fitter: its tables are the measured fit errors, and its
samples follow them."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from phorhum_cli.body.fit import FIT_BONES
from phorhum_cli.body.params import BodyParams
from phorhum_cli.body.perturb import BONE_BIAS, BONE_SIGMA, PHENOTYPE_ERR, perturb_body

RESULTS = Path(__file__).resolve().parents[2] / "eval" / "fit" / "results.json"


def _fit_errors():
    rows = [r for r in json.loads(RESULTS.read_text())["rows"] if not r["failed"]]
    bones = {b: np.array([r["bone_rotvec_err"][b] for r in rows]) for b in FIT_BONES}
    pheno = {k: np.array([r["phenotype_err"][k] for r in rows]) for k in PHENOTYPE_ERR}
    return bones, pheno


def test_tables_are_the_measured_fit_errors():
    """Re-measuring the fitter (benchmarks/fit.py --json eval/fit/results.json) without updating
    the perturbation fails here: the network would train on errors the fitter no longer makes."""
    bones, pheno = _fit_errors()
    for b in FIT_BONES:
        np.testing.assert_allclose(BONE_BIAS[b], bones[b].mean(0), atol=0.002, err_msg=b)
        np.testing.assert_allclose(BONE_SIGMA[b], bones[b].std(0), atol=0.002, err_msg=b)
    for k, (mu, sd) in PHENOTYPE_ERR.items():
        assert abs(mu - pheno[k].mean()) < 0.002 and abs(sd - pheno[k].std()) < 0.002, k


def _body() -> BodyParams:
    return BodyParams(phenotype={"gender": 0.5, "muscle": 0.5, "weight": 0.5, "proportions": 0.5, "height": 0.5},
                      bone_rotvecs={b: [0.0, 0.0, 0.0] for b in FIT_BONES},
                      rotation=np.eye(3), translation=np.array([0.0, 0.0, 3.0]))


def test_samples_follow_the_tables():
    rng = np.random.default_rng(0)
    n = 3000
    draws = [perturb_body(_body(), rng) for _ in range(n)]
    for b in ("lowerarm01.R", "spine03", "upperleg01.L"):
        e = np.array([d.bone_rotvecs[b] for d in draws])
        # 3000 draws: the mean is within 4 standard errors, the spread within 6 %
        assert np.all(np.abs(e.mean(0) - BONE_BIAS[b]) < 4 * np.asarray(BONE_SIGMA[b]) / np.sqrt(n)), b
        np.testing.assert_allclose(e.std(0), BONE_SIGMA[b], rtol=0.06, err_msg=b)
    # the elbow errs about its hinge ~5x more than off it, as the fitter does
    e = np.array([d.bone_rotvecs["lowerarm01.L"] for d in draws])
    assert e[:, 0].std() > 4 * e[:, 1].std()
    w = np.array([d.phenotype["weight"] for d in draws])
    assert abs(w.mean() - (0.5 + PHENOTYPE_ERR["weight"][0])) < 0.01
    assert all(d.phenotype["height"] == 0.5 for d in draws[:50])  # height is not perturbed


def test_scale_zero_is_the_true_body():
    b = _body()
    b.bone_rotvecs["head"] = [0.1, -0.2, 0.3]
    q = perturb_body(b, np.random.default_rng(1), scale=0.0)
    assert q.bone_rotvecs == b.bone_rotvecs and q.phenotype == b.phenotype
    np.testing.assert_array_equal(q.rotation, b.rotation)
