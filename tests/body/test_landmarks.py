"""Calibrating MediaPipe's landmarks onto Anny's keypoint definitions (no MediaPipe, no Anny)."""
from __future__ import annotations

import numpy as np

from phorhum_cli.body.landmarks import TORSO_AXIS_OFFSETS, Landmarks, calibrate
from phorhum_cli.body.model import KEYPOINTS

I = KEYPOINTS.index


def _upright(tilt_deg: float = 0.0) -> Landmarks:
    """A person whose torso is 200 px long (hips at y 300, shoulders at y 100 of a 512 crop),
    turned ``tilt_deg`` in the image plane about the hip midpoint."""
    K = len(KEYPOINTS)
    px = np.full((K, 2), 256.0)
    px[I("left_shoulder")], px[I("right_shoulder")] = (296, 100), (216, 100)
    px[I("left_hip")], px[I("right_hip")] = (286, 300), (226, 300)
    px[I("left_ankle")], px[I("right_ankle")] = (280, 480), (232, 480)
    a = np.radians(tilt_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    px = (px - (256, 300)) @ R.T + (256, 300)
    return Landmarks(ndc=px / 256.0 - 1.0, visibility=np.ones(K), world=np.zeros((K, 3)), mask=None, size=512)


def test_offsets_move_keypoints_along_the_torso_axis():
    lm = _upright()
    out = calibrate(lm)
    d = out.pixels() - lm.pixels()  # (K, 2) px; image y grows downward
    # hips offset -0.03 torso lengths (down): 0.03 * 200 px = 6 px toward larger y, none across
    np.testing.assert_allclose(d[I("left_hip")], [0.0, 6.0], atol=1e-9)
    np.testing.assert_allclose(d[I("right_ankle")], [0.0, 200 * -TORSO_AXIS_OFFSETS["right_ankle"]], atol=1e-9)
    # keypoints without an offset (nose, wrists, knees) stay where MediaPipe put them
    for k in ("nose", "left_wrist", "right_knee"):
        assert np.abs(d[I(k)]).max() == 0.0
    assert out.visibility is lm.visibility and out.size == 512
    np.testing.assert_array_equal(lm.pixels()[I("left_hip")], [286, 300])  # input untouched


def test_axis_follows_a_tilted_torso_and_scale_zero_is_identity():
    lm = _upright(30.0)
    d = calibrate(lm).pixels() - lm.pixels()
    down = np.array([-np.sin(np.radians(30.0)), np.cos(np.radians(30.0))])  # the tilted "down"
    np.testing.assert_allclose(d[I("left_hip")], 6.0 * down, atol=1e-9)
    assert calibrate(lm, scale=0.0) is lm


def test_unseen_torso_leaves_landmarks_alone():
    lm = _upright()
    lm.visibility[I("left_hip")] = 0.0
    assert calibrate(lm) is lm


def test_unseen_parts():
    """Legs unseen without knees and ankles; feet unseen with knees but no ankle, heel or toe."""
    from phorhum_cli.body.landmarks import Landmarks
    from phorhum_cli.body.model import KEYPOINTS
    from phorhum_cli.body.photo import unseen_parts

    def lm(hidden):
        vis = np.array([0.0 if any(h in n for h in hidden) else 0.9 for n in KEYPOINTS], np.float32)
        K = len(KEYPOINTS)
        return Landmarks(np.zeros((K, 2), np.float32), vis, np.zeros((K, 3), np.float32), None, 512)

    assert unseen_parts(lm([])) == []
    assert unseen_parts(lm(["knee", "ankle", "heel", "toe"])) == ["legs"]
    assert unseen_parts(lm(["ankle", "heel", "toe"])) == ["feet"]
    assert unseen_parts(lm(["left_knee", "left_ankle"])) == []  # one leg seen is enough
    v = lm([]); v.visibility[:] = 0.4  # below FitConfig.min_visibility: as good as unseen
    assert unseen_parts(v) == ["legs"]
    # where the landmarks lie: a standing person (torso 200 px) shows legs and feet; knees and
    # ankles squeezed up to the hips (MediaPipe below a portrait) are not legs
    up = _upright()
    up.visibility[:] = 0.9
    px = up.pixels()
    for side, x in (("left", 280), ("right", 232)):
        px[I(f"{side}_knee")] = (x, 470)
        for n in ("ankle", "heel", "big_toe"):
            px[I(f"{side}_{n}")] = (x, 620)
    full = Landmarks(px / 256.0 - 1.0, up.visibility, up.world, None, 512)
    assert unseen_parts(full) == []
    squeezed = px.copy()
    squeezed[[I(n) for n in KEYPOINTS if any(p in n for p in ("knee", "ankle", "heel", "toe"))], 1] = 320
    assert unseen_parts(Landmarks(squeezed / 256.0 - 1.0, up.visibility, up.world, None, 512)) == ["legs"]
    cut = px.copy()
    cut[[I(n) for n in KEYPOINTS if any(p in n for p in ("ankle", "heel", "toe"))], 1] = 440  # 0.7 torso lengths
    assert unseen_parts(Landmarks(cut / 256.0 - 1.0, up.visibility, up.world, None, 512)) == ["feet"]


def test_outside_photo():
    """Landmarks in the crop's padding map outside the original photo."""
    from phorhum_cli.body.photo import outside_photo

    K = len(KEYPOINTS)
    ndc = np.zeros((K, 2), np.float32)
    ndc[0] = (0.0, 0.9)  # crop pixel (256, 486) at size 512
    lm = Landmarks(ndc, np.ones(K, np.float32), np.zeros((K, 3), np.float32), None, 512)
    # a 400 x 300 photo scaled by 1 and shifted by (56, 56): it covers crop pixels 56..455 x 56..355
    out = outside_photo(lm, {"scale": 1.0, "offset": [56.0, 56.0], "size": 512}, (300, 400, 3))
    assert out[0] and not out[1:].any()


def _mirror(lm33: np.ndarray, wl33: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What MediaPipe would report on the mirrored crop: x -> 1 - x, left and right exchanged."""
    from phorhum_cli.body.landmarks import _BLAZE_MIRROR

    m, w = lm33[_BLAZE_MIRROR].copy(), wl33[_BLAZE_MIRROR].copy()
    m[:, 0] = 1.0 - m[:, 0]
    w[:, 0] = -w[:, 0]
    return m, w


def test_mirrored_landmarks_merge_back_onto_the_crop():
    from phorhum_cli.body.landmarks import _BLAZE_MIRROR, FLIP_AGREE, _merge_mirrored

    assert sorted(_BLAZE_MIRROR) == list(range(33))
    assert (_BLAZE_MIRROR[_BLAZE_MIRROR] == np.arange(33)).all()  # an involution
    rng = np.random.default_rng(0)
    lm = np.concatenate([rng.uniform(0.2, 0.8, (33, 2)), rng.uniform(0.5, 1.0, (33, 1))], 1)
    wl = rng.normal(0, 0.3, (33, 3))
    # the mirrored run agrees up to a small jitter: the merge is the mean of the two
    mb, wb = _mirror(lm + [0.01, -0.01, 0.0], wl)
    out, w = _merge_mirrored((lm, wl), (mb, wb))
    np.testing.assert_allclose(out[:, :2], lm[:, :2] + [0.005, -0.005], atol=1e-12)
    np.testing.assert_allclose(w, wl, atol=1e-12)
    # the left wrist (15) 0.1 apart (0.2 NDC > FLIP_AGREE): the more visible estimate is kept
    other = lm.copy()
    other[15, :2] += [0.1, 0.0]
    other[15, 2] = 0.99
    lm[15, 2] = 0.6
    mb, wb = _mirror(other, wl)
    out, _ = _merge_mirrored((lm, wl), (mb, wb))
    assert 2 * 0.1 > FLIP_AGREE
    np.testing.assert_allclose(out[15], other[15], atol=1e-12)
    np.testing.assert_allclose(out[16], lm[16], atol=1e-12)


def test_a_mirrored_run_labelled_the_other_way_keeps_one_labelling():
    """A back view MediaPipe takes for a front view in one of the two images: mirrored back, its
    left landmarks lie on the crop's right ones. The merge must then match them by position, not
    by label (mixing the labellings put a left shoulder and a right hip on the same side)."""
    from phorhum_cli.body.landmarks import _merge_mirrored

    rng = np.random.default_rng(1)
    lm = np.concatenate([rng.uniform(0.2, 0.8, (33, 2)), rng.uniform(0.5, 1.0, (33, 1))], 1)
    lm[11:, 0] = np.where(np.arange(11, 33) % 2 == 1, 0.35, 0.65)  # left side at x 0.35, right at 0.65
    wl = rng.normal(0, 0.3, (33, 3))
    m, w = lm.copy(), wl.copy()  # labelled by image side in the mirrored image: no exchange
    m[:, 0] = 1.0 - m[:, 0]
    w[:, 0] = -w[:, 0]
    m[:, 2] = 1.0  # and more visible everywhere, so a label-wise merge would take its points
    out, _ = _merge_mirrored((lm, wl), (m, w))
    np.testing.assert_allclose(out[:, :2], lm[:, :2], atol=1e-12)


def test_a_dark_scene_takes_the_brightened_run_whole_only_when_it_sees_the_legs_better():
    """Leg landmarks (BlazePose 25-32) seen at 0.3 in the crop's own run and at 0.9 in the
    brightened one: taken whole in a dark scene, never in a bright one (there the brightened run
    only fills in), and not for a gain below WHOLE_RUN_LEG_GAIN."""
    from phorhum_cli.body.landmarks import WHOLE_RUN_LEG_GAIN, _leg_visibility, _whole_run_wins

    rng = np.random.default_rng(2)
    lm = np.concatenate([rng.uniform(0.2, 0.8, (33, 2)), np.full((33, 1), 0.9)], 1)
    wl = rng.normal(0, 0.3, (33, 3))
    first = lm.copy()
    first[25:33, 2] = 0.3
    assert abs(_leg_visibility((first, wl)) - 0.3) < 1e-9 and abs(_leg_visibility((lm, wl)) - 0.9) < 1e-9
    assert _whole_run_wins((first, wl), (lm, wl), lum_scene=0.1, below=0.25)
    assert not _whole_run_wins((first, wl), (lm, wl), lum_scene=0.3, below=0.25)
    close = first.copy()
    close[25:33, 2] = 0.3 + 0.8 * WHOLE_RUN_LEG_GAIN
    assert not _whole_run_wins((first, wl), (close, wl), lum_scene=0.1, below=0.25)
    # a brightened run with too few landmarks to fit never wins
    few = lm.copy()
    few[:29, 2] = 0.0  # only the heels and toes left: 4 landmarks
    assert _leg_visibility((few, wl)) == -1.0 and not _whole_run_wins((first, wl), (few, wl), 0.1, 0.25)
