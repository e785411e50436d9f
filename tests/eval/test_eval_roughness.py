"""The roughness metric (mean angle between neighbouring pixels' normals) on analytic normal maps."""
import math

import numpy as np
import pytest

from phorhum_cli.eval import metrics
from phorhum_cli.eval.runner import mean_row, roughness_scores


def sphere_normals(r: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic normal map of a sphere of radius r pixels centred in a size² image."""
    y, x = np.mgrid[0:size, 0:size] + 0.5 - size / 2
    rho2 = (x ** 2 + y ** 2) / r ** 2
    inside = rho2 < 1.0
    n = np.stack([x / r, y / r, np.sqrt(np.clip(1.0 - rho2, 0.0, None))], axis=-1) * inside[..., None]
    return n, inside


def test_flat_plane_is_zero():
    n = np.zeros((32, 40, 3))
    n[...] = (0.3, -0.2, 0.9)  # any constant normal, not unit length
    assert metrics.normal_roughness(n) == 0.0


def test_sphere_centre_turns_one_radian_per_radius():
    # A pixel step h on a sphere of radius r pixels turns the normal by h / r radians where the
    # surface faces the camera: 1 / 60 rad = 0.9549 degrees here.
    r = 60.0
    n, _ = sphere_normals(r, 128)
    y, x = np.mgrid[0:128, 0:128] + 0.5 - 64
    centre = x ** 2 + y ** 2 < (0.1 * r) ** 2
    assert metrics.normal_roughness(n, centre) == pytest.approx(math.degrees(1.0 / r), rel=2e-3)


def test_sphere_disc_matches_chords_and_continuum():
    r = 60.0
    n, inside = sphere_normals(r, 128)
    got = metrics.normal_roughness(n, inside)
    # Exact, computed another way: the angle between two normals of a sphere is the arc
    # between the surface points, 2 asin(chord / 2r), over every right/down pair inside.
    y, x = np.mgrid[0:128, 0:128] + 0.5 - 64
    p = np.stack([x, y, np.sqrt(np.clip(r ** 2 - x ** 2 - y ** 2, 0.0, None))], axis=-1)
    arcs = []
    for a, b, ok in ((p[:, :-1], p[:, 1:], inside[:, :-1] & inside[:, 1:]),
                     (p[:-1], p[1:], inside[:-1] & inside[1:])):
        arcs.append(2 * np.arcsin(np.linalg.norm(a[ok] - b[ok], axis=-1) / (2 * r)))
    assert got == pytest.approx(math.degrees(np.concatenate(arcs).mean()), rel=1e-9)
    # The continuum mean over the disc is pi / (2 r) rad (1.5 degrees); pixels cut the
    # integrable rim singularity short, which leaves 1.38 degrees at r = 60.
    assert got == pytest.approx(1.379, abs=0.002)
    assert 0.9 < got / math.degrees(math.pi / (2 * r)) < 1.0


@pytest.mark.parametrize("square, expected", [(1, 20.0), (8, 20.0 * 7 / 63)])
def test_checkerboard_of_two_normals_20_degrees_apart(square, expected):
    # 64 x 64 pixels in squares of `square` pixels: a row of 63 pairs crosses 64 / square - 1
    # edges, every one of them 20 degrees; the same holds for columns.
    t = math.radians(10.0)
    a, b = np.array([math.sin(t), 0, math.cos(t)]), np.array([-math.sin(t), 0, math.cos(t)])
    i, j = np.mgrid[0:64, 0:64] // square
    n = np.where(((i + j) % 2 == 0)[..., None], a, b)
    assert metrics.normal_roughness(n) == pytest.approx(expected, rel=1e-9)


def test_mask_pairs_and_empty():
    n = np.zeros((8, 8, 3))
    n[..., 2] = 1.0
    n[:, 4:] = (1.0, 0.0, 0.0)  # a 90-degree crease between columns 3 and 4
    left = np.zeros((8, 8), bool)
    left[:, :4] = True
    assert metrics.normal_roughness(n, left) == 0.0  # the crease pairs leave the mask
    # all 8 x 7 horizontal + 7 x 8 vertical pairs; 8 of them cross the crease
    assert metrics.normal_roughness(n) == pytest.approx(90.0 * 8 / 112)
    assert math.isnan(metrics.normal_roughness(n, np.zeros((8, 8), bool)))
    with pytest.raises(ValueError):
        metrics.normal_roughness(n, np.ones((4, 4), bool))


def test_ratio_is_one_for_identical_maps_and_means_are_ratios_of_means():
    n, inside = sphere_normals(20.0, 48)
    s = roughness_scores(n, n, inside)
    assert s["roughness_ratio"] == 1.0
    assert s["roughness_pred_deg"] == s["roughness_true_deg"] > 0
    # The evaluator's input is a decoded colour render: (n + 1) / 2 * 2 - 1 gives the same.
    assert roughness_scores((n + 1) / 2 * 2 - 1, n, inside)["roughness_ratio"] == pytest.approx(1.0)
    assert math.isnan(metrics.roughness_ratio(1.0, 0.0))
    rows = [{"example": "a", "roughness_pred_deg": 2.0, "roughness_true_deg": 1.0, "roughness_ratio": 2.0},
            {"example": "b", "roughness_pred_deg": 4.0, "roughness_true_deg": 4.0, "roughness_ratio": 1.0}]
    assert mean_row(rows)["roughness_ratio"] == pytest.approx(6.0 / 5.0)
