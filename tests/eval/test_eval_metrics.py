"""Metrics of phorhum_cli.eval.metrics against analytic values."""
import numpy as np
import pytest
import trimesh
from skimage.metrics import peak_signal_noise_ratio, structural_similarity

from phorhum_cli.eval import metrics


def sphere(r=1.0):
    return trimesh.creation.icosphere(subdivisions=5, radius=r)


def test_chamfer_self_is_zero():
    m = sphere(0.4)  # 2 m^2, about a person's skin area
    g = metrics.geometry_metrics(m, m, n_points=100_000, n_p2s=2_000, n_volume=20_000)
    # Independent samples of the same surface: only the sample spacing (~4.5 mm) remains,
    # a floor of ~0.01 in the paper's x1e-3 Chamfer units.
    assert g.chamfer_l2 < 1.5e-5
    assert g.chamfer_l1_cm < 0.25
    assert g.p2s_rec_to_gt_cm < 0.01 and g.p2s_gt_to_rec_cm < 0.01
    assert g.normal_consistency > 0.995
    assert g.iou == pytest.approx(1.0)


def test_sphere_vs_scaled_sphere_matches_analytic_distance():
    r, s = 0.5, 1.2
    a, b = sphere(r), sphere(s * r)
    g = metrics.geometry_metrics(a, b, n_points=50_000, n_p2s=5_000, n_volume=50_000)
    d = abs(s - 1) * r  # 0.1 m between concentric spheres
    assert g.chamfer_l2 == pytest.approx(2 * d ** 2, rel=0.03)
    assert g.chamfer_l1_cm == pytest.approx(100 * d, rel=0.03)
    assert g.p2s_rec_to_gt_cm == pytest.approx(100 * d, rel=0.01)
    assert g.p2s_gt_to_rec_cm == pytest.approx(100 * d, rel=0.01)
    assert g.normal_consistency > 0.99
    assert g.iou == pytest.approx(1 / s ** 3, abs=0.02)


def test_iou_of_offset_boxes():
    a = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    b = a.copy()
    b.apply_translation((0.5, 0.25, 0.0))
    inter = 0.5 * 0.75
    expected = inter / (2 - inter)
    assert metrics.volume_iou(a, b, n=100_000) == pytest.approx(expected, abs=0.02)


def test_normal_consistency_identical_is_one():
    m = trimesh.creation.box(extents=(1.0, 0.6, 0.3))
    p, n = metrics.sample_surface(m, 5000)
    assert metrics.normal_consistency(p, n, p, n) == pytest.approx(1.0)


def test_psnr_ssim_agree_with_skimage():
    rng = np.random.default_rng(0)
    gt = rng.uniform(size=(64, 64, 3))
    pred = np.clip(gt + rng.normal(0, 0.05, gt.shape), 0, 1)
    assert metrics.psnr(gt, pred) == pytest.approx(peak_signal_noise_ratio(gt, pred, data_range=1.0))
    assert metrics.ssim(gt, pred) == pytest.approx(
        structural_similarity(gt, pred, data_range=1.0, channel_axis=-1))
    # Constant error 0.1 -> MSE 0.01 -> 20 dB, also when masked.
    mask = np.zeros((64, 64), bool)
    mask[10:30, 5:50] = True
    assert metrics.psnr(gt, np.clip(gt, 0, 0.9) * 0 + gt + 0.1, mask) == pytest.approx(20.0)
    assert metrics.ssim(gt, gt, mask) == pytest.approx(1.0)


def test_lpips_is_none_without_local_weights():
    if metrics.lpips_available():
        pytest.skip("LPIPS weights are installed here")
    img = np.zeros((16, 16, 3))
    assert metrics.image_metrics(img, img)["lpips"] is None


def test_front_overlap_scores_split_the_union():
    """Two 10 x 10 squares, one shifted by 2 px: IoU 80 / 120, 20 % missed and 20 % added; inside
    both, colours 0.5 against 0.6 are 20 dB apart, while the union compares 40 pixels with black."""
    from phorhum_cli.eval.runner import IMAGE_KEYS, front_overlap_scores

    g = np.zeros((32, 32), bool)
    g[5:15, 5:15] = True
    r = np.roll(g, 2, axis=1)
    gt = {k: np.where(g[..., None], 0.5, 0.0).repeat(3, -1) for k in IMAGE_KEYS}
    rec = {k: np.where(r[..., None], 0.6, 0.0).repeat(3, -1) for k in IMAGE_KEYS}
    s = front_overlap_scores(gt, rec, g, r)
    assert s["front_mask_iou"] == pytest.approx(80 / 120)
    assert s["front_missed"] == pytest.approx(0.2) and s["front_extra"] == pytest.approx(0.2)
    for k in IMAGE_KEYS:
        assert s[f"{k}_psnr_both"] == pytest.approx(20.0)
        assert metrics.psnr(gt[k], rec[k], g | r) < 12.0
