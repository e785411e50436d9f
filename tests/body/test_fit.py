"""The body fitter on landmarks made from known Anny bodies (no MediaPipe: the truth is exact)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from phorhum_cli import camera
from phorhum_cli.body.fit import FitConfig, fit_body, initial_yaw
from phorhum_cli.body.landmarks import BLAZE_OF_KEYPOINT, Landmarks
from phorhum_cli.body.metrics import pa_mpjpe, view_class
from phorhum_cli.body.model import ANNY_TO_CAMERA, KEYPOINTS, get_body
from phorhum_cli.body.params import BodyParams

PHEN = {"gender": 0.8, "age": 0.6, "muscle": 0.5, "weight": 0.4, "height": 0.6, "proportions": 0.5}
POSE = {"upperarm01.L": [-0.2, 0.5, 0.0], "upperarm01.R": [0.1, -0.3, 0.0], "lowerarm01.L": [-0.8, 0.0, 0.0],
        "lowerleg01.R": [0.3, 0.0, 0.0], "upperleg01.R": [0.2, 0.05, 0.0]}


def _yaw(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ ANNY_TO_CAMERA


@pytest.fixture(scope="module")
def body():
    return get_body("cpu")


def _landmarks(body, true: BodyParams, swap: bool = False) -> Landmarks:
    """What a perfect landmark detector would report for ``true`` (optionally with MediaPipe's
    back-view mistake: every left/right label exchanged)."""
    k = body.keypoints(true)
    vis = np.where(BLAZE_OF_KEYPOINT >= 0, 1.0, 0.0)
    lm = Landmarks(ndc=camera.project_np(k), visibility=vis, world=k - k[[11, 12]].mean(0), mask=None, size=512)
    return lm.swapped() if swap else lm


def test_recovers_known_pose(body):
    """Keypoints of a known body: joints come back within 27 mm after Procrustes, reprojection < 2 px
    (24.0 mm with the pose prior centred on Anny's A-pose, 24.8 with it centred on hanging arms:
    depth the keypoints do not fix is the prior's; the bound leaves room for BLAS rounding)."""
    true = BodyParams(PHEN, POSE, _yaw(0.3), np.array([0.05, 0.1, 2.8]))
    # exact landmarks reward more iterations than MediaPipe's noisy ones, where the default
    # stops early (FitConfig.steps): the energy's optimum is what this test checks
    res = fit_body(body, _landmarks(body, true), None, FitConfig(steps=(25, 60, 35)))
    kt, kf = body.keypoints(true), body.keypoints(res.params)
    assert pa_mpjpe(kf, kt) < 0.027
    assert res.mean_residual_px < 2.0 and res.converged
    assert res.facing == "camera" and not res.labels_swapped
    assert set(res.params.phenotype) == set(PHEN) and all(0 <= v <= 1 for v in res.params.phenotype.values())


def test_back_view_resolves_facing(body):
    """From behind, with the labels exchanged the way MediaPipe errs, the fit still turns the body
    away from the camera (it exchanges them back) and finds the joints."""
    true = BodyParams(PHEN, POSE, _yaw(math.pi - 0.25), np.array([0.0, 0.1, 2.8]))
    assert view_class(true.rotation, true.translation) == "back"
    lm = _landmarks(body, true, swap=True)
    assert abs(initial_yaw(lm) - 0.25) < 0.5  # the mislabelled landmarks look like a front view
    res = fit_body(body, lm, None, FitConfig())
    assert res.facing == "away" and res.labels_swapped
    assert pa_mpjpe(body.keypoints(res.params), body.keypoints(true)) < 0.04


def test_silhouette_keeps_body_inside_mask(body):
    """With a mask, the fitted body's vertices project inside it (an 8 px dilated body mask)."""
    import cv2

    true = BodyParams(PHEN, POSE, _yaw(0.0), np.array([0.0, 0.1, 2.8]))
    v = body.mesh(true)
    uv = (camera.project_np(v) + 1) * 256
    mask = np.zeros((512, 512), np.uint8)
    cv2.fillPoly(mask, list(np.round(uv[body.faces]).astype(np.int32)), 1)
    mask = cv2.dilate(mask, np.ones((17, 17), np.uint8)).astype(np.float32)
    res = fit_body(body, _landmarks(body, true), mask, FitConfig())
    q = np.clip(np.round((camera.project_np(body.mesh(res.params)) + 1) * 256).astype(int), 0, 511)
    assert mask[q[:, 1], q[:, 0]].mean() > 0.99


def test_real_photo_front_view_keeps_the_legs_straight(body):
    """pifu_ryota stands with straight legs; from the front the photo cannot show knees bent
    toward the camera, and without the straight-leg prior the fit squats (25-45 deg, depending on
    the crop, the iterations and the other priors; ~20 with it)."""
    from dataclasses import replace
    from pathlib import Path

    from phorhum_cli.body.photo import fit_photo
    from phorhum_cli.io.images import load_image

    img = load_image(Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png")

    def knees(cfg):
        rv = fit_photo(img, "pifu_ryota", cfg=cfg).fit.params.bone_rotvecs
        return [math.degrees(np.linalg.norm(rv[b])) for b in ("lowerleg01.L", "lowerleg01.R")]

    assert max(knees(FitConfig())) < 27.0  # the default (80 iterations, pose prior 0.05: 12 / 11 deg)
    # the prior's own effect shows when the fit runs long enough to squat without it, under a
    # weaker pose prior (at w_pose 0.05 the pose prior alone keeps these knees straight with or
    # without it) and without the legs' world landmarks, which since 2026-12-21 hold the legs
    # too. On the matted crop that reconstruct and fit use, its matte refined on the photo's
    # edges (seventeenth session): 20.5 deg with the prior, 26.9 without (MediaPipe's own matte
    # at w_pose 0.02: 20.5 / 25.5; before the world landmarks held the legs: 20 / 26-45)
    long = FitConfig(steps=(25, 60, 35), w_pose=0.01, w_kp3d_legs=0.0)
    with_prior, without = knees(long), knees(replace(long, w_knee=0.0))
    assert max(with_prior) < 27.0 and max(without) > max(with_prior) + 3.0, (with_prior, without)


def test_side_view_arms_hang_at_the_prior_not_in_depth(body):
    """Seen from the side, an arm's abduction is depth: the landmarks cannot show it, and the far
    arm's elbow and wrist are hidden (MediaPipe reports them with low visibility). The pose prior
    decides, and it is centred on hanging arms (FitConfig.prior_pose), not on Anny's A-pose rest,
    which spread both arms 0.3 rad too far into depth."""
    from dataclasses import replace

    pose = dict(POSE, **{"upperarm01.L": [0.0, 0.35, 0.0], "upperarm01.R": [0.0, -0.35, 0.0],
                         "lowerarm01.L": [-0.3, 0.0, 0.0], "lowerarm01.R": [-0.3, 0.0, 0.0]})
    true = BodyParams(PHEN, pose, _yaw(math.pi / 2), np.array([0.0, 0.1, 2.8]))  # left side to the camera
    assert view_class(true.rotation, true.translation) == "side"
    lm = _landmarks(body, true)
    far = [KEYPOINTS.index(k) for k in ("right_elbow", "right_wrist")]
    lm = Landmarks(ndc=lm.ndc, visibility=np.where(np.isin(np.arange(len(lm.visibility)), far), 0.1, lm.visibility),
                   world=lm.world, mask=None, size=512)

    def abduction_error(cfg):  # |fitted - true| arm-down angle of the hidden far arm (rad)
        return abs(-fit_body(body, lm, None, cfg).params.bone_rotvecs["upperarm01.R"][1] - 0.35)

    hanging, a_pose = abduction_error(FitConfig()), abduction_error(replace(FitConfig(), prior_pose=()))
    assert hanging < 0.15 and a_pose > hanging + 0.1, (hanging, a_pose)


def test_hidden_motion_weights_follow_the_view():
    """Seen from the front a limb's forward swing is depth, seen from the side its abduction:
    those prior weights are raised to the stiffness, every other weight stays 1."""
    import torch

    from phorhum_cli.body.fit import FIT_BONES, hidden_motion_weights

    R = torch.tensor(np.stack([_yaw(0.0), _yaw(math.pi / 2), _yaw(math.pi)]), dtype=torch.float32)
    m = hidden_motion_weights(R, 6.0)
    assert m.shape == (3, len(FIT_BONES), 3)
    limbs = [FIT_BONES.index(b) for b in ("upperarm01.L", "upperarm01.R", "upperleg01.L", "upperleg01.R")]
    others = [j for j in range(len(FIT_BONES)) if j not in limbs]
    np.testing.assert_allclose(m[:, limbs, 0].numpy(), [[6.0] * 4, [1.0] * 4, [6.0] * 4], atol=1e-5)  # swing
    np.testing.assert_allclose(m[:, limbs, 1].numpy(), [[1.0] * 4, [6.0] * 4, [1.0] * 4], atol=1e-5)  # abduction
    assert float(m[:, limbs, 2].max()) == 1.0 and float(m[:, others].max()) == 1.0
    assert float(hidden_motion_weights(R, 1.0).max()) == 1.0


def test_side_view_arm_depth_from_the_prior_not_from_squeezed_world_landmarks(body):
    """MediaPipe's world landmarks hold a side view's arms close to the body (the fit set: wrists
    83 mm out from the shoulder on average against the truth's 225). Given world landmarks
    squeezed like that, the default fit (arms' world weight 0.2, hidden abduction 6x stiffer)
    keeps the near arm's abduction closer to the truth than the previous weights did (0.05 rad off
    against 0.19)."""
    from dataclasses import replace

    pose = dict(POSE, **{"upperarm01.L": [0.0, 0.3, 0.0], "upperarm01.R": [0.0, -0.3, 0.0],
                         "lowerarm01.L": [-0.25, 0.0, 0.0], "lowerarm01.R": [-0.25, 0.0, 0.0]})
    true = BodyParams(PHEN, pose, _yaw(math.pi / 2), np.array([0.0, 0.1, 2.8]))  # left side to the camera
    lm = _landmarks(body, true)
    w = lm.world.copy()
    for side in ("left", "right"):  # squeeze elbow and wrist depth (= abduction here) toward the shoulder
        s = KEYPOINTS.index(f"{side}_shoulder")
        for part in ("elbow", "wrist"):
            k = KEYPOINTS.index(f"{side}_{part}")
            w[k, 2] = w[s, 2] + 0.35 * (w[k, 2] - w[s, 2])
    lm = Landmarks(ndc=lm.ndc, visibility=lm.visibility, world=w, mask=None, size=512)

    def abduction_error(cfg):  # |fitted - true| abduction of the near (left) arm, rad
        return abs(fit_body(body, lm, None, cfg).params.bone_rotvecs["upperarm01.L"][1] - 0.3)

    now = abduction_error(FitConfig())
    before = abduction_error(replace(FitConfig(), w_kp3d_arms=1.0, w_kp3d_legs=0.2, hidden_stiffness=1.0))
    assert now < 0.12 and before > now + 0.05, (now, before)


def test_facing_cue_reads_the_face_depth():
    from phorhum_cli.body.fit import facing_cue

    K = {n: i for i, n in enumerate(KEYPOINTS)}
    vis = np.ones(len(KEYPOINTS))

    def lm(nose_z, ear_z, v=vis):
        w = np.zeros((len(KEYPOINTS), 3))
        w[K["nose"], 2], w[K["left_ear"], 2], w[K["right_ear"], 2] = nose_z, ear_z, ear_z
        return Landmarks(ndc=np.zeros((len(KEYPOINTS), 2)), visibility=v, world=w, mask=None, size=512)

    assert facing_cue(lm(-0.10, 0.0)) == 1.0  # nose 10 cm nearer the camera than the ears
    assert facing_cue(lm(0.10, 0.0)) == -1.0
    assert facing_cue(lm(0.02, 0.0)) == 0.0  # within the margin: a side view, undecided
    hidden = vis.copy()
    hidden[K["nose"]] = 0.2
    assert facing_cue(lm(-0.10, 0.0, hidden)) == 0.0


def test_portrait_faces_the_camera(body):
    """matplotlib_grace_hopper, head and shoulders: every 2D landmark is explained about as well by
    the body turned around with its left and right exchanged (that hypothesis won by 0.324 against
    0.333 without the face term, facing away). MediaPipe's world landmarks put her nose 13 cm in
    front of her ears, and the face term keeps the fit facing the camera."""
    from dataclasses import replace
    from pathlib import Path

    from phorhum_cli.body.photo import fit_photo
    from phorhum_cli.io.images import load_image

    img = load_image(Path(__file__).resolve().parents[2] / "examples" / "matplotlib_grace_hopper.jpg")
    pf = fit_photo(img, "matplotlib_grace_hopper")
    assert pf.fit.facing == "camera" and not pf.fit.labels_swapped and pf.fit.converged
    assert fit_photo(img, "matplotlib_grace_hopper", cfg=replace(FitConfig(), w_face=0.0)).fit.facing == "away"

    # her arms are below the photo's edge: the silhouette term must not fold them up into it
    # (with the crop's mask as it is, empty beyond the photo, the forearms came up level, the
    # wrists 2 cm below the elbows and 37 cm in front of the shoulders; now 13 cm and 24 cm)
    from phorhum_cli.detect import crop_person

    def wrist_drop(params):  # (m) how far each wrist hangs below its elbow (camera y is down)
        k = body.keypoints(params)
        return min(float(k[KEYPOINTS.index(f"{s}_wrist"), 1] - k[KEYPOINTS.index(f"{s}_elbow"), 1])
                   for s in ("left", "right"))

    raw_mask = crop_person(img, name="gh", size=512, matte=True).mask
    assert wrist_drop(pf.fit.params) > 0.08
    assert wrist_drop(fit_body(body, pf.landmarks, raw_mask, FitConfig()).params) < 0.05


def test_outside_photo_map_marks_the_padding():
    from phorhum_cli.body.photo import outside_photo_map

    # a 100 x 50 (h x w) photo scaled 2x into a 512 crop, its top-left corner at crop (100, 20)
    m = outside_photo_map({"scale": 2.0, "offset": [100.0, 20.0], "size": 512}, (100, 50, 3), 256)
    assert m.shape == (256, 256) and m.dtype == np.float32
    # crop px 100..200 across and 20..220 down hold the photo: at the 256 map, 50..100 and 10..110
    assert m[60, 75] == 0.0 and m[10, 75] == 0.0 and m[108, 52] == 0.0
    assert m[5, 75] == 1.0 and m[60, 45] == 1.0 and m[60, 102] == 1.0 and m[115, 75] == 1.0
    assert abs(float(m.mean()) - (1 - 50 * 100 / 256 ** 2)) < 0.01


def test_an_underexposed_photo_fits_like_the_photo(body):
    """pifu_ryota at 5 % of its exposure (MediaPipe alone finds nobody in it): detected on its
    brightened copy, the fit converges with its keypoints within a few pixels of the photo's fit
    (measured: 2.4 px on average, 5.3 at most, of the 512² crop, 3.5 / 8.4 with the twentieth
    session's fitter, 4.0 / 10.0 since the hidden keypoints are down-weighted: the largest is
    the right heel, which both fits take as hidden behind its foot and so hold less firmly)."""
    from pathlib import Path

    import torch

    from phorhum_cli import camera
    from phorhum_cli.body.photo import fit_photo
    from phorhum_cli.io.images import load_image

    img = load_image(Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png")
    dark = (img.astype(np.float32) * 0.05).astype(np.uint8)
    a, b = fit_photo(img, "pifu_ryota"), fit_photo(dark, "dark")
    assert b.fit.converged and b.fit.facing == a.fit.facing == "camera"

    def px(pf):
        k = torch.from_numpy(body.keypoints(pf.fit.params)).float()[None]
        return (camera.project(k)[0].numpy() + 1.0) * 256.0

    d = np.linalg.norm(px(a) - px(b), axis=1)
    assert d.mean() < 4.5 and d.max() < 12.0, (d.mean(), d.max())


def test_the_far_arm_of_a_side_view_is_hidden(body):
    """hidden_keypoints: seen from the side, the far wrist and elbow lie behind the body, the
    near ones do not (Anny's rest A-pose)."""
    import torch

    from phorhum_cli.body.fit import hidden_keypoints

    true = BodyParams(PHEN, {}, _yaw(math.pi / 2), np.array([0.0, 0.1, 2.8]))
    assert view_class(true.rotation, true.translation) == "side"
    k = torch.tensor(body.keypoints(true), dtype=torch.float32)[None]
    v = torch.tensor(body.mesh(true), dtype=torch.float32)[None]
    hidden = hidden_keypoints(k, v)[0].numpy()
    i = KEYPOINTS.index
    far, near = sorted(("left", "right"), key=lambda s: -float(k[0, i(f"{s}_wrist"), 2]))
    assert hidden[i(f"{far}_wrist")] and hidden[i(f"{far}_elbow")]
    assert not hidden[i(f"{near}_wrist")] and not hidden[i(f"{near}_elbow")]
    assert not hidden[i("nose")]


def test_a_wrong_hidden_wrist_pulls_the_arm_less(body):
    """A side view whose far wrist landmark is 40 px off (MediaPipe's guess at a joint it cannot
    see, reported as visible): with the hidden keypoints down-weighted (the default) the fitted
    far wrist lies nearer its true place than with every keypoint at full weight."""
    true = BodyParams(PHEN, {}, _yaw(math.pi / 2 - 0.2), np.array([0.0, 0.1, 2.8]))
    lm = _landmarks(body, true)
    k = body.keypoints(true)
    i = KEYPOINTS.index
    far = max(("left", "right"), key=lambda s: float(k[i(f"{s}_wrist"), 2]))
    ndc = lm.ndc.copy()
    ndc[i(f"{far}_wrist")] += np.array([40.0, -25.0]) / 256.0
    import dataclasses

    lm = dataclasses.replace(lm, ndc=ndc)
    err = {}
    for w in (1.0, FitConfig.occluded_weight):
        res = fit_body(body, lm, None, FitConfig(occluded_weight=w))
        err[w] = float(np.linalg.norm(body.keypoints(res.params)[i(f"{far}_wrist")] - k[i(f"{far}_wrist")]))
    assert FitConfig.occluded_weight < 1.0
    assert err[FitConfig.occluded_weight] < 0.8 * err[1.0]


def test_the_fit_runs_on_one_thread_and_restores_torchs(body, monkeypatch):
    """fit_body runs on one of torch's threads (small tensors: a second one only synchronises)
    and gives torch its thread count back; the body is the same bit for bit as with two."""
    import torch

    import phorhum_cli.body.fit as fit_mod

    true = BodyParams(PHEN, POSE, _yaw(0.3), np.array([0.05, 0.1, 2.8]))
    lm = _landmarks(body, true)
    cfg = FitConfig(steps=(3, 6, 0))
    seen = []
    real_run = fit_mod._fit_body
    monkeypatch.setattr(fit_mod, "_fit_body", lambda *a: (seen.append(torch.get_num_threads()), real_run(*a))[1])
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        one = fit_body(body, lm, None, cfg)
        assert seen == [1] and torch.get_num_threads() == 2
        two = real_run(body, lm, None, cfg, None)  # the same fit on torch's two threads
    finally:
        torch.set_num_threads(before)
    assert one.params.bone_rotvecs == two.params.bone_rotvecs
    assert np.array_equal(one.params.translation, two.params.translation)
    assert np.array_equal(one.params.rotation, two.params.rotation)
