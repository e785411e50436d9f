"""Placement in front of THE camera and the framing definition (no Anny)."""
import numpy as np
import pytest

from phorhum_cli import camera
from phorhum_cli.synth.framing import distance_for_height, framing_of_mask, framing_of_points
from phorhum_cli.synth.scene import place_subject


def _person(height):
    """A person-sized point cloud in Anny's frame (Z up): a 0.5 x 0.3 x height box."""
    rng = np.random.default_rng(0)
    return rng.uniform([-0.25, -0.15, -height / 2], [0.25, 0.15, height / 2], size=(4000, 3))


@pytest.mark.parametrize("height", [1.5, 1.75, 1.98])
def test_placement_keeps_the_person_in_the_box_and_framed(height):
    pts = _person(height)
    lo, hi = camera.box_bounds()
    for k in range(20):
        pl = place_subject(pts, np.random.default_rng(k))
        q = pts @ pl.rotation.T + pl.translation
        assert (q >= lo).all() and (q <= hi).all()
        assert abs(pl.distance - camera.SUBJECT_DISTANCE) <= 0.25 + 1e-9
        frac, centre = framing_of_points(q)
        assert abs(frac - pl.height_fraction) < 1e-9
        assert np.abs(centre).max() < 0.06
        assert 0.6 < frac < 0.95
        # metric size is kept: the rotation is a rotation
        assert np.allclose(pl.rotation @ pl.rotation.T, np.eye(3), atol=1e-9)


def test_yaw_zero_faces_the_camera():
    pl = place_subject(_person(1.7), np.random.default_rng(0), yaw=0.0)
    forward = pl.rotation @ np.array([0.0, -1.0, 0.0])  # Anny faces -Y
    up = pl.rotation @ np.array([0.0, 0.0, 1.0])
    assert forward[2] < -0.99 and up[1] < -0.99  # toward the camera; up is -y


def test_distance_for_nominal_framing():
    d = distance_for_height(1.792, camera.SUBJECT_HEIGHT_FRACTION)
    assert abs(d - camera.SUBJECT_DISTANCE) < 1e-3


def test_framing_of_mask():
    m = np.zeros((100, 100), dtype=np.uint8)
    m[10:90, 40:60] = 1
    frac, c = framing_of_mask(m)
    assert abs(frac - 0.8) < 1e-9 and np.allclose(c, [0.0, 0.0])
