"""Similarity ICP recovers a known rotation, translation and scale."""
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from phorhum_cli.eval.icp import Similarity, icp_similarity, umeyama


def asymmetric_points(n=20_000):
    body = trimesh.creation.box(extents=(0.4, 1.6, 0.25))
    arm = trimesh.creation.box(extents=(0.5, 0.1, 0.1))
    arm.apply_translation((0.4, -0.5, 0.0))
    head = trimesh.creation.icosphere(subdivisions=3, radius=0.15)
    head.apply_translation((0.05, -0.95, 0.05))
    m = trimesh.util.concatenate([body, arm, head])
    p, _ = trimesh.sample.sample_surface(m, n, seed=0)
    return np.asarray(p)


def test_umeyama_exact():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(100, 3))
    true = Similarity(Rotation.from_euler("xyz", [30, -20, 60], degrees=True).as_matrix(),
                      np.array([0.3, -1.0, 2.0]), 1.7)
    est = umeyama(src, true.apply(src))
    assert np.allclose(est.rotation, true.rotation, atol=1e-9)
    assert est.scale == pytest.approx(1.7)
    assert np.allclose(est.translation, true.translation)


def test_icp_recovers_rigid_transform_and_scale():
    gt = asymmetric_points()
    true = Similarity(Rotation.from_euler("xyz", [8, -12, 5], degrees=True).as_matrix(),
                      np.array([0.05, -0.1, 0.4]), 1.25)
    # The reconstruction is the GT seen through the inverse transform (different samples).
    inv_rot = true.rotation.T
    inv = Similarity(inv_rot, -(inv_rot @ true.translation) / true.scale, 1.0 / true.scale)
    rec = inv.apply(asymmetric_points()[::-1][:15_000])
    est = icp_similarity(rec, gt, iterations=100, trim=0.95)
    assert est.scale == pytest.approx(true.scale, rel=0.01)
    angle = np.degrees(np.arccos(np.clip((np.trace(est.rotation.T @ true.rotation) - 1) / 2, -1, 1)))
    assert angle < 1.0
    assert np.allclose(est.translation, true.translation, atol=0.01)
    assert np.abs(est.apply(rec[:100]) - true.apply(rec[:100])).max() < 0.02
