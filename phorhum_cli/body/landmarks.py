"""MediaPipe Pose landmarks of the person in a crop: what the body fit is fitted to.

MediaPipe's landmark model was trained on real photos, which is why the body comes from it and
not from phorhum's own network. It runs on the square crop that ``phorhum_cli.detect`` frames
like the training renders, so the crop's pixels are phorhum's camera: NDC u = 2 x / S - 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NoPersonError
from .constants import KEYPOINTS

# BlazePose index of each of Anny's regressor keypoints (-1: BlazePose has none).
_BLAZE = {"nose": 0, "left_eye": 2, "right_eye": 5, "left_ear": 7, "right_ear": 8,
          "left_shoulder": 11, "right_shoulder": 12, "left_elbow": 13, "right_elbow": 14,
          "left_wrist": 15, "right_wrist": 16, "left_hip": 23, "right_hip": 24, "left_knee": 25,
          "right_knee": 26, "left_ankle": 27, "right_ankle": 28, "left_big_toe": 31,
          "right_big_toe": 32, "left_small_toe": -1, "right_small_toe": -1, "left_heel": 29,
          "right_heel": 30}
BLAZE_OF_KEYPOINT = np.array([_BLAZE[k] for k in KEYPOINTS])
"""(K,) BlazePose landmark index of each Anny keypoint, -1 where there is none."""

MIN_VISIBLE = 6
"""Fewer confidently seen keypoints than this and the photo cannot be fitted."""

TORSO_AXIS_OFFSETS: dict[str, float] = {
    "left_hip": -0.03, "right_hip": -0.03, "left_shoulder": -0.01, "right_shoulder": -0.015,
    "left_ankle": -0.025, "right_ankle": -0.025, "left_heel": -0.025, "right_heel": -0.03,
    "left_big_toe": -0.03, "right_big_toe": -0.025}
"""Systematic offset of MediaPipe's landmarks from Anny's keypoints, in torso lengths along the
torso axis (hips -> shoulders, + = up), added to MediaPipe's positions by :func:`calibrate`.
Medians of (true - MediaPipe) over 79 generated *training* examples of every view
(``examples/landmark_bias.py data/train 30``): BlazePose's hip landmark sits 2-5 % of the torso
above the hip joint Anny's regressor places, its ankles and feet 2-3 % above Anny's. Across the
torso axis the medians are ~0 and are left alone. It is a difference in the two keypoint
definitions, not in the renders, which is why it is applied to photos too."""


@dataclass
class Landmarks:
    """MediaPipe Pose landmarks mapped onto Anny's keypoints (order of ``model.KEYPOINTS``)."""

    ndc: np.ndarray
    """(K, 2) float: keypoint positions in the crop's NDC (phorhum's camera)."""
    visibility: np.ndarray
    """(K,) float in [0, 1]; 0 for keypoints BlazePose does not have."""
    world: np.ndarray
    """(K, 3) float: MediaPipe's world landmarks (metres, hip-centred, x right, y down, z away
    from the camera), zeros where missing."""
    mask: np.ndarray | None
    """(S, S) float32 in [0, 1]: MediaPipe's person segmentation of the crop, or None."""
    size: int
    """S, the crop's side in pixels."""
    brightened: bool = False
    """Whether some landmarks (or the matte) came from MediaPipe's run on the brightened crop of a
    dark person (``detect_landmarks(brighten_below=...)``)."""

    def swapped(self) -> "Landmarks":
        """The same landmarks with every left/right label exchanged (a back-view hypothesis)."""
        perm = [KEYPOINTS.index(_swap_name(k)) for k in KEYPOINTS]
        return Landmarks(self.ndc[perm], self.visibility[perm], self.world[perm], self.mask, self.size,
                         self.brightened)

    def pixels(self) -> np.ndarray:
        """(K, 2) positions in crop pixels."""
        return (self.ndc + 1.0) * 0.5 * self.size


def calibrate(lm: Landmarks, offsets: dict[str, float] = TORSO_AXIS_OFFSETS, scale: float = 1.0) -> Landmarks:
    """``lm`` with each keypoint in ``offsets`` moved by ``scale * offset`` torso lengths along the
    torso axis measured on the landmarks themselves (hip midpoint -> shoulder midpoint in the
    crop). Unchanged when the four torso landmarks are not all seen or the torso has no length."""
    i = KEYPOINTS.index
    torso = [i(k) for k in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]
    if scale == 0 or not offsets or bool((lm.visibility[torso] <= 0).any()):
        return lm
    px = lm.pixels()
    up = 0.5 * (px[torso[0]] + px[torso[1]]) - 0.5 * (px[torso[2]] + px[torso[3]])  # (2,) px
    length = float(np.linalg.norm(up))
    if length < 1e-6:
        return lm
    ndc = lm.ndc.copy()
    for k, o in offsets.items():
        ndc[i(k)] += scale * o * up * (2.0 / lm.size)  # torso lengths -> px -> NDC
    return Landmarks(ndc=ndc, visibility=lm.visibility, world=lm.world, mask=lm.mask, size=lm.size,
                     brightened=lm.brightened)


def _swap_name(k: str) -> str:
    return k.replace("left", "@").replace("right", "left").replace("@", "right")


_BLAZE_MIRROR = np.array([0, 4, 5, 6, 1, 2, 3, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17, 20, 19, 22, 21,
                          24, 23, 26, 25, 28, 27, 30, 29, 32, 31])
"""BlazePose's 33 landmarks with left and right exchanged (for a mirrored image)."""

FLIP_AGREE = 0.06
"""With ``flip``: the two estimates of a landmark (crop and mirrored crop, NDC) are averaged when
they lie within this of each other (~15 px of a 512 crop); farther apart they are two different
guesses, and the more visible one is kept instead of a point between them."""


def _pose_arrays(res) -> tuple[np.ndarray, np.ndarray] | None:
    """(33, 3) [x, y, visibility] in [0, 1] crop coordinates and (33, 3) world landmarks."""
    if res.pose_landmarks is None:
        return None
    lm = np.array([[p.x, p.y, p.visibility] for p in res.pose_landmarks.landmark], np.float64)
    wl = (np.array([[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark], np.float64)
          if res.pose_world_landmarks is not None else np.zeros((33, 3)))
    return lm, wl


BRIGHT_FILL_BELOW = 0.5
"""The brightened run of a dark person fills in only the landmarks the crop's own run sees less
than this (``detect_landmarks(brighten_below=...)``). Averaging the two runs or taking the more
visible one, as for the mirrored run, fitted three of the 60 fit-set people 35-90 mm worse in
PA-MPJPE (the brightened run put a dress's legs mid-skirt) for gains of 4-10 mm on others."""


def _merge_mirrored(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Combine the landmarks of the crop (``a``) and of the mirrored crop (``b``, still in the
    mirrored frame): each landmark the mean of the two where they agree (FLIP_AGREE), else the
    more visible one.

    Mirrored back, ``b``'s left and right are exchanged — unless MediaPipe labelled the two
    images by opposite conventions (a back view it took for a front view in one of them): then
    its landmarks land on the other side's. Whichever of the two assignments puts ``b`` closer to
    ``a`` is used, so one labelling holds for the whole skeleton (mixing the two gave a body
    with a left shoulder and a right hip on the same side); which labelling is the person's true
    left is the fitter's facing decision, as without the mirrored run."""
    return _merge_runs(a, b, mirrored=True)


def _merge_runs(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray],
                mirrored: bool = False, fill_below: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Combine two landmark sets of one person, (33, 3) crop landmarks [x, y, visibility] and
    (33, 3) world landmarks each: the mean where they agree within FLIP_AGREE, else the more
    visible one, under whichever of ``b``'s two left/right labellings lies closer to ``a``.
    ``mirrored``: ``b`` is of the mirrored crop (its x and labels are mirrored back first).
    ``fill_below``: ``b`` only fills in the landmarks ``a`` sees less than this (where ``b`` sees
    them better); every other landmark is ``a``'s own, not averaged."""
    lm_a, wl_a = a
    best = None
    perms = (_BLAZE_MIRROR, np.arange(33)) if mirrored else (np.arange(33), _BLAZE_MIRROR)
    for perm in perms:
        lm_b, wl_b = b[0][perm].copy(), b[1][perm].copy()
        if mirrored:
            lm_b[:, 0] = 1.0 - lm_b[:, 0]
            wl_b[:, 0] = -wl_b[:, 0]
        seen = np.minimum(lm_a[11:, 2], lm_b[11:, 2]) > 0.5  # the body's landmarks (not the face)
        w = seen if seen.any() else np.ones_like(seen)
        cost = float((np.linalg.norm(lm_a[11:, :2] - lm_b[11:, :2], axis=1) * w).sum() / w.sum())
        if best is None or cost < best[0] - 1e-9:
            best = (cost, lm_b, wl_b)
    _, lm_b, wl_b = best
    agree = np.linalg.norm(2.0 * (lm_a[:, :2] - lm_b[:, :2]), axis=1) <= FLIP_AGREE  # NDC distance
    pick_a = lm_a[:, 2] >= lm_b[:, 2]
    if fill_below is not None:
        pick_a |= lm_a[:, 2] >= fill_below
        agree[:] = False
    lm = np.where(agree[:, None], 0.5 * (lm_a + lm_b), np.where(pick_a[:, None], lm_a, lm_b))
    wl = np.where(agree[:, None], 0.5 * (wl_a + wl_b), np.where(pick_a[:, None], wl_a, wl_b))
    return lm, wl


WHOLE_RUN_LEG_GAIN = 0.05
"""In a dark scene (the whole crop's median luminance below ``brighten_below``) the brightened run
replaces the first one whole, matte aside, when its eight leg landmarks (knees, ankles, heels,
toes) are seen on average at least this much better. Filling in only the unseen landmarks kept
the first run's legs where MediaPipe had guessed them in the dark (held-out fit sets: the four
people this changes fitted 10-60 mm better in PA-MPJPE, none worse)."""

_LEG_KEYPOINTS = np.where(np.isin(BLAZE_OF_KEYPOINT, np.arange(25, 33)))[0]
"""Keypoint indices of BlazePose's leg landmarks 25-32."""


def _keypoint_arrays(lm: np.ndarray, wl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BlazePose's (33, 3) crop landmarks [x, y, visibility] and (33, 3) world landmarks as Anny's
    keypoints: (K, 2) NDC, (K,) visibility (0 where BlazePose has none, x0.3 outside the crop,
    where MediaPipe extrapolated a guess) and (K, 3) world positions."""
    have = BLAZE_OF_KEYPOINT >= 0
    idx = np.where(have, BLAZE_OF_KEYPOINT, 0)
    ndc = np.where(have[:, None], lm[idx, :2] * 2.0 - 1.0, 0.0)
    vis = np.where(have, lm[idx, 2], 0.0)
    outside = np.any(np.abs(ndc) > 1.0, axis=1)
    vis = np.where(outside, vis * 0.3, vis)
    world = np.where(have[:, None], wl[idx], 0.0)
    return ndc, vis, world


def _leg_visibility(found: tuple[np.ndarray, np.ndarray]) -> float:
    """Mean visibility of the leg keypoints of one run; -1 when it has too few keypoints to fit."""
    vis = _keypoint_arrays(*found)[1]
    return float(vis[_LEG_KEYPOINTS].mean()) if int((vis > 0.5).sum()) >= MIN_VISIBLE else -1.0


def _whole_run_wins(first: tuple[np.ndarray, np.ndarray], lit: tuple[np.ndarray, np.ndarray],
                    lum_scene: float, below: float) -> bool:
    """Whether the brightened run (``lit``) replaces the crop's own (``first``) whole: in a dark
    scene (``lum_scene`` < ``below``), when it sees the legs better by WHOLE_RUN_LEG_GAIN.
    ``first`` / ``lit``: (33, 3) crop landmarks [x, y, visibility] and (33, 3) world landmarks."""
    return lum_scene < below and _leg_visibility(lit) >= _leg_visibility(first) + WHOLE_RUN_LEG_GAIN


def detect_landmarks(crop_rgb: np.ndarray, name: str = "image", flip: bool = False,
                     brighten_below: float = 0.0) -> Landmarks:
    """Run MediaPipe Pose (full model, static image) on a square crop (S, S, 3) uint8.

    ``flip``: also run it on the mirrored crop and combine the two (test-time augmentation,
    :func:`_merge_mirrored`; twice the landmark time).

    ``brighten_below``: where the person (median luminance in MediaPipe's own matte,
    ``detect.exposure.person_luminance``) or the whole crop is darker than it, also run it
    (mirrored too with ``flip``) on the crop brightened from the darker of the two to
    ``exposure.DARK_TARGET`` (``exposure.brightened``). In a dark scene (the whole crop below it)
    that run replaces the first whole when it sees the legs better (:data:`WHOLE_RUN_LEG_GAIN`);
    otherwise, for a dark person, a run brightened from the person's luminance only fills in the
    landmarks the first one does not see (:data:`BRIGHT_FILL_BELOW`, :func:`_merge_runs`). The
    matte is the larger of the runs'. Raises NoPersonError when Pose finds nobody or too few
    keypoints to fit a body.
    """
    from ..detect.exposure import brightened, person_luminance
    from ..detect.people import _mp, pose_graph
    from ..io.native import quiet_native_stderr

    S = int(crop_rgb.shape[0])
    mp = _mp()

    def run(pose, img):  # -> ((33, 3), (33, 3)) landmarks or None, segmentation mask or None
        res = pose.process(np.ascontiguousarray(img))
        found = _pose_arrays(res)
        if found is not None and flip:
            mirrored = _pose_arrays(pose.process(np.ascontiguousarray(img[:, ::-1])))
            if mirrored is not None:
                found = _merge_mirrored(found, mirrored)
        seg = None if res.segmentation_mask is None else np.asarray(res.segmentation_mask, np.float32)
        return found, seg

    with quiet_native_stderr(), pose_graph(mp) as pose:
        found, mask = run(pose, crop_rgb)
        lit = None
        if brighten_below > 0.0:
            lum_person = person_luminance(crop_rgb, mask)
            lum_scene = person_luminance(crop_rgb, None)
            lum = min(lum_person, lum_scene)
            if lum < brighten_below:
                lit, lit_mask = run(pose, brightened(crop_rgb, lum))
                if lit is None:
                    pass
                elif found is None or _whole_run_wins(found, lit, lum_scene, brighten_below):
                    found = lit
                elif lum_person < brighten_below:  # a dark person: fill in only what the first run missed
                    if lum_person != lum:  # brightened from the person's own luminance
                        lit, lit_mask = run(pose, brightened(crop_rgb, lum_person))
                    if lit is not None:
                        found = _merge_runs(found, lit, fill_below=BRIGHT_FILL_BELOW)
                else:  # a dark scene, a person bright enough: the first run stands
                    lit = None
                if lit is not None:
                    mask = lit_mask if mask is None or lit_mask is None else np.maximum(mask, lit_mask)
    if found is None:
        raise NoPersonError(f"{name}: MediaPipe Pose found no body landmarks; pass a photo with one clearly "
                            "visible, mostly upright person")
    ndc, vis, world = _keypoint_arrays(*found)
    if int((vis > 0.5).sum()) < MIN_VISIBLE:
        raise NoPersonError(f"{name}: only {int((vis > 0.5).sum())} body landmarks are clearly visible "
                            f"(need {MIN_VISIBLE}); pass a photo that shows more of the person")
    return Landmarks(ndc=ndc, visibility=vis, world=world, mask=mask, size=S, brightened=lit is not None)
