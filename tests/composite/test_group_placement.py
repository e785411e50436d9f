"""Group placement: every person of a group photo mapped back into the photo's own camera.

The check is the picture itself: a point of a person's reconstruction (crop camera, depth
normalised) must project, through the photo camera, to the photo pixel it came from through the
crop; scaling people onto one ground plane must not move them in the picture.
"""
from __future__ import annotations

import numpy as np
import pytest

from phorhum_cli import camera
from phorhum_cli.composite import placement as P


def _crop_to_photo(points: np.ndarray, tf: dict) -> np.ndarray:
    """Photo pixel centres (N, 2) of result-frame points seen through the crop camera."""
    uv = camera.project_np(points)
    size = tf["size"]
    crop_px = (uv + 1.0) * size / 2.0 - 0.5
    return (crop_px - np.asarray(tf["offset"])) / tf["scale"]


def _photo_px(points: np.ndarray, cam: P.PhotoCamera) -> np.ndarray:
    return points[:, :2] / points[:, 2:3] * cam.focal_px + np.array([(cam.width - 1) / 2, (cam.height - 1) / 2])


def _tf(x0, y0, side, size=512):
    s = size / side
    return {"scale": s, "offset": [-x0 * s, -y0 * s], "window": [x0, y0, side], "size": size}


def _person(t):
    """A box person 1.7 m tall in the result frame (depth normalised to 2.8 m): (500, 3).

    Fitted at translation t, it is 1.7 * t_z / 2.8 m tall."""
    rng = np.random.default_rng(0)
    v = rng.uniform([-0.25, -0.85, -0.15], [0.25, 0.85, 0.15], (500, 3))
    return v + np.asarray(t) * camera.SUBJECT_DISTANCE / t[2]


@pytest.mark.parametrize("window", [(100, 50, 700), (1100, 300, 420), (20, 500, 300)])
@pytest.mark.parametrize("fov", [None, 60.0])
def test_points_land_on_their_photo_pixels(window, fov):
    cam = P.PhotoCamera.from_fov(1600, 900, fov)
    tf = _tf(*window)
    t = np.array([0.03, 0.05, 3.4])
    v = _person(t)
    pl = P.person_placement(tf, cam, v, t)
    # the body root lands exactly on its pixel ...
    root_res = t * camera.SUBJECT_DISTANCE / t[2]
    err_root = np.abs(_photo_px(np.asarray(pl["root"])[None], cam) - _crop_to_photo(root_res[None], tf)).max()
    assert err_root < 1e-6
    assert np.allclose(P.to_photo_frame(pl, root_res[None])[0], pl["root"], atol=1e-9)
    # ... and the person around it near its pixels. The crop is a sub-window of the photo, not
    # a rotated camera, so a person reconstructed from it and turned to face its ray is drawn
    # up to 1 / cos(angle off the axis) wider than the crop showed; its height stays.
    a, b = _photo_px(P.to_photo_frame(pl, v), cam), _crop_to_photo(v, tf)
    angle = np.radians(np.hypot(pl["yaw_deg"], pl["pitch_deg"]))
    wide = np.ptp(a[:, 0]) / np.ptp(b[:, 0])
    assert 0.99 < wide < 1.03 / np.cos(angle)
    assert np.ptp(a[:, 1]) / np.ptp(b[:, 1]) == pytest.approx(1.0, abs=0.04)
    assert np.abs(a - b).max() < 0.06 * window[2]
    # metric: reconstructed "as if at 2.8 m", fitted 3.4 m away
    assert pl["metric_scale"] == pytest.approx(3.4 / 2.8)
    assert pl["height_m"] == pytest.approx(1.7 * 3.4 / 2.8, rel=0.02)


def test_crop_right_of_centre_turns_the_person():
    cam = P.PhotoCamera.from_fov(1600, 900)
    left = P.person_placement(_tf(0, 200, 500), cam, _person(np.array([0, 0, 2.8])), None)
    right = P.person_placement(_tf(1100, 200, 500), cam, _person(np.array([0, 0, 2.8])), None)
    assert left["yaw_deg"] < -10 and right["yaw_deg"] > 10
    assert left["feet"][0] < 0 < right["feet"][0]
    assert left["source"].startswith("nominal")


def test_ground_alignment_keeps_the_picture_and_levels_the_feet():
    cam = P.PhotoCamera.from_fov(1600, 900)
    # the second person is drawn smaller and higher: farther away on the same floor
    t1, t2 = np.array([0.0, 0.0, 2.8]), np.array([0.0, 0.0, 2.9])
    v1, v2 = _person(t1), _person(t2)
    pls = [P.person_placement(_tf(200, 100, 800), cam, v1, t1), P.person_placement(_tf(900, 120, 480), cam, v2, t2)]
    before = [_photo_px(P.to_photo_frame(p, v), cam) for p, v in zip(pls, (v1, v2))]
    ground = P.align_to_ground(pls, [True, True])
    after = [_photo_px(P.to_photo_frame(p, v), cam) for p, v in zip(pls, (v1, v2))]
    for b, a in zip(before, after):
        assert np.abs(a - b).max() < 1e-6
    assert pls[0]["feet"][1] == pytest.approx(ground) and pls[1]["feet"][1] == pytest.approx(ground)
    assert pls[1]["feet"][2] > pls[0]["feet"][2] + 0.5  # the one drawn higher stands farther back
    # nobody usable: no ground
    assert P.align_to_ground([dict(pls[0])], [False]) is None


def test_composite_placement_rebuilds_the_photo_frame():
    """Composite's (x, z, yaw, scale) on the ground reproduces the photo-frame feet and size."""
    cam = P.PhotoCamera.from_fov(1600, 900)
    t = np.array([0.0, 0.0, 3.1])
    v = _person(t)
    pl = P.person_placement(_tf(1000, 100, 600), cam, v, t)
    c = P.composite_placement(pl)
    assert (c["x"], c["z"]) == pytest.approx((pl["feet"][0], pl["feet"][2]))
    assert c["scale"] * (v[:, 1].max() - v[:, 1].min()) == pytest.approx(pl["height_m"])
    assert c["yaw"] == pytest.approx(pl["yaw_deg"])


def test_implausible_field_of_view_is_refused():
    from phorhum_cli.errors import ConfigError

    with pytest.raises(ConfigError, match="field of view"):
        P.PhotoCamera.from_fov(100, 100, 200.0)
