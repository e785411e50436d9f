"""Fit the Anny body to one person crop: shape, pose and placement in phorhum's camera.

Energy (minimised with Adam in torch on the CPU, all hypotheses in one batch):

* ``kp2d``  robust (pseudo-Huber), visibility-weighted reprojection of Anny's keypoints onto
  MediaPipe's 2D landmarks under ``phorhum_cli.camera``;
* ``kp3d``  Anny's keypoints against MediaPipe's 3D world landmarks after a similarity alignment
  (they carry the depth that 2D lacks: which arm is in front); legs weigh little because
  MediaPipe's world depths put the ankles 10-25 cm behind the hips of standing people;
* ``sil``   body vertices must project inside the person's mask (the mask's outside distance
  transform sampled with ``grid_sample``); clothing, hair and held objects make the mask larger
  than the body, so nothing pulls the body outward: it is fitted inside the silhouette;
* ``prior`` bone rotations small (spine and neck stiffer), elbows and knees bend only the
  anatomical way, the body upright, phenotype near the population mean.

Stages: placement only, then pose + shape on keypoints, then + silhouette. Two hypotheses run
side by side: MediaPipe's left/right labels as given and exchanged (from behind, MediaPipe
often labels a person as if seen from the front); the fit that explains landmarks and
silhouette better wins, which also decides whether the person faces the camera.
"""
from __future__ import annotations

import contextlib

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from .. import camera
from .adam import Adam
from .deps import import_roma
from .landmarks import Landmarks
from .model import ANNY_TO_CAMERA, KEYPOINTS, PHENOTYPES, AnnyBody
from .params import BodyParams

log = logging.getLogger(__name__)

FIT_BONES: tuple[str, ...] = (
    "spine03", "spine01", "neck01", "head", "upperarm01.L", "upperarm01.R", "lowerarm01.L",
    "lowerarm01.R", "upperleg01.L", "upperleg01.R", "lowerleg01.L", "lowerleg01.R", "foot.L", "foot.R")
"""Bones whose rotations are fitted (Anny local-ref rotation vectors)."""

FIT_PHENOTYPES: tuple[str, ...] = ("gender", "muscle", "weight", "height", "proportions")
"""Phenotype values that are fitted; age stays at FitConfig.age (adult)."""

_K = {k: i for i, k in enumerate(KEYPOINTS)}
_BONE_PRIOR = {"spine03": 8.0, "spine01": 8.0, "neck01": 4.0, "head": 2.0, "foot.L": 2.0, "foot.R": 2.0}


@dataclass(frozen=True)
class FitConfig:
    """How the body is fitted."""

    steps: tuple[int, int, int] = (15, 40, 25)
    """Adam iterations of the three stages (placement; pose + shape; + silhouette). On the 60
    fit-set people (2026-12-21, seventeenth session) PA-MPJPE / Procrustes IoU / 2D keypoint
    error 39.4 mm / 0.630 / 8.4 px for (10, 30, 20) against 39.6 / 0.631 / 8.0 for these 80
    iterations, ~0.4 s faster; but the network around those fits lost 0.04 dB of normal, shading
    and albedo PSNR on the 25 test examples (better on 10 of 25; IoU the same), with the true
    mask and with the detector's: the 2D alignment is what the images see. Kept at 80.
    Earlier, on 20
    generated people (benchmarks/fit.py's set, every 3rd) PA-MPJPE / Procrustes IoU were
    57.2 mm / 0.559 for (40, 100, 60), 57.0 / 0.557 for (25, 60, 35), 56.1 / 0.564 for
    (20, 50, 30), 54.4 / 0.568 for these 80 iterations and 54.3 / 0.569 for (10, 30, 20): the
    landmarks are noisier than what the priors allow, so stopping early costs nothing there. On
    the real photo pifu_ryota the keypoint residual is 4.3 / 4.4 / 4.8 px for 120 / 80 / 60."""
    lr: float = 0.03
    """Adam learning rate (rotation vectors in radians, translation in metres, phenotype logits)."""
    age: float = 0.6
    """Anny age value held fixed (0.5 ~ 25 years, 0.6 ~ 35)."""
    sigma_px: float = 6.0
    """Scale (crop pixels at 512) of the robust reprojection term."""
    w_kp2d: float = 1.0
    w_kp3d: float = 0.05
    """Weight of the world-landmark term: a tie-breaker only. On the real photo pifu_ryota
    MediaPipe's world landmarks put the hanging wrists 19 cm in front of the hips, and at 0.3
    they pulled the arms forward (wrists 15 cm in front of the hips vs 3 cm without); on 60
    generated people weights 0 / 0.3 / 1 gave PA-MPJPE 63 / 64 / 68 mm."""
    w_kp3d_legs: float = 1.0
    """Relative weight of knees, ankles and feet in it (shoulders and hips 0.5, face 0.2)."""
    w_kp3d_arms: float = 0.2
    """Relative weight of elbows and wrists in it. MediaPipe's world landmarks hold the arms
    close to the body: on the fit set's 25 side views the wrists' sideways offset from the
    shoulder (depth, in that view) is 83 mm on average against the truth's 225, correlated 0.26
    with it (a constant would err less), while their legs do carry depth. With the arms at 1
    and the legs at 0.2 (before 2026-12-21), or without the term, PA-MPJPE was 51.4 / 54.2 mm on
    the side views and 41.5 / 38.6 on the back views (front 29.9 / 30.2); with arms 0.2 and legs 1
    (and a 3x stiffer abduction prior, see ``hidden_stiffness``) 48.7 / 38.4 (front 29.1)."""
    w_sil: float = 0.5
    sil_sigma_px: float = 15.0
    """Scale (px at 512) beyond which a vertex outside the mask stops pulling harder."""
    w_pose: float = 0.05
    """Weight of the pose prior (squared rotation-vector distance from ``prior_pose``, spine and
    neck stiffer). Once the prior was centred on hanging arms, a stronger one helped where the
    truth is known (60 fit-set people, PA-MPJPE / Procrustes IoU: 0.02: 51.1 mm / 0.583; 0.05:
    47.4 / 0.600; 0.1: 44.8 / 0.612; 0.2: 42.5 / 0.625) — but generated poses lie close to that
    centre and real ones need not: the keypoint residual of the real photos pifu_ryota /
    skimage_camera (a man bent over his tripod) grows 4.8 / 7.0 px -> 5.0 / 8.0 (0.05), 5.5 / 9.9
    (0.1) and 5.8 / 13.6 (0.2, past the 12 px convergence limit). 0.05 keeps real poses."""
    elbow_offaxis: float = 3.0
    """Pose-prior weight of the lower arms' y and z rotation relative to their x rotation (the
    elbow is a hinge: its flexion is about x). With 1, a raised arm bent 0.8 rad (tests/body/
    test_fit.py's pose) reached its wrist by turning the forearm sideways instead of bending
    it, and 1.2 % of the body's vertices stayed outside a mask dilated by 8 px (PA-MPJPE 28 mm);
    with 3 none did (19 mm). On the fit set 3 and 10 scored within noise of 1."""
    hidden_stiffness: float = 6.0
    """Pose-prior weight, relative to the seen case, of a limb swing the view hides in depth
    (:func:`hidden_motion_weights`: an arm's or leg's abduction seen from the side, its forward
    swing seen from the front or back). On the 60 fit-set people (world-landmark weights as
    above), PA-MPJPE side / front / back: 48.6 / 29.3 / 38.4 mm with 3, 48.1 / 29.1 / 38.5 with 6;
    instead a uniformly 3x stiffer arm abduction, in every view: 48.7 / 29.1 / 38.4; both 48.0 /
    29.2 / 38.1 (not kept: noise). 2D landmarks below ``min_visibility`` kept at weight 0.1 / 0.3
    instead of dropped: side 48.4 / 49.8 (not kept)."""
    w_face: float = 0.1
    face_cue_m: float = 0.04
    """The face term (:func:`facing_cue`): a fit whose nose lies on the other side of its ears
    (in depth) than MediaPipe's world landmarks put it pays ``w_face`` (depth error / 2 cm)^2.
    Without it the left/right-swapped hypothesis, turned around, won on the portrait
    matplotlib_grace_hopper by 0.324 against 0.332 (its fit faced away from the camera)."""
    w_hinge: float = 1.0
    w_upright: float = 0.5
    w_shape: float = 0.02
    w_balance: float = 0.05
    """Weight of the balance prior: (depth offset of the shoulders from the ankles / 10 cm)^2."""
    w_knee: float = 0.1
    """Weight of the straight-leg prior: (knee flexion beyond ``knee_free`` / 0.35 rad)^2 per leg.
    A photo from the front does not show whether the knees are bent toward the camera: without
    it the real photo pifu_ryota (straight legs) came out with both knees bent 42-45 deg (a squat
    seen from the side), with it about 20 deg. On 20 generated people (benchmarks/fit.py's set,
    every 3rd) the unthresholded form at weight 0.05 changed PA-MPJPE 56.7 -> 57.2 mm and
    Procrustes IoU 0.560 -> 0.559: no loss where the truth is known."""
    knee_free: float = 0.25
    """Knee flexion (rad) the straight-leg prior leaves free: relaxed and walking knees bend."""
    min_visibility: float = 0.5
    """Landmarks with a lower MediaPipe visibility are ignored."""
    landmark_calibration: float = 1.0
    """Share of ``landmarks.TORSO_AXIS_OFFSETS`` (the median offset of MediaPipe's hips,
    shoulders, ankles and feet from Anny's keypoints) added to MediaPipe's landmarks before the
    fit; 0 fits them as detected. Applied where MediaPipe runs (``photo.fit_crop``). On the 60
    generated fit-set people: 2D keypoint error 11.4 -> 11.1 px (closer in 39 of 60), PA-MPJPE
    52.2 -> 52.4 mm and Procrustes IoU 0.575 -> 0.574 (3D unchanged within noise)."""
    landmark_flip: bool = True
    """Also run MediaPipe on the mirrored crop and combine the two landmark sets
    (``landmarks.detect_landmarks(flip=True)``: the mean where the two agree within
    ``FLIP_AGREE``, else the more visible one, under one labelling): test-time augmentation
    against MediaPipe's per-photo noise, at one more Pose inference (~0.05-0.15 s). On the 60
    generated fit-set people: PA-MPJPE 47.4 -> 42.1 mm, Procrustes IoU 0.600 -> 0.612, 2D
    keypoint error 10.9 -> 8.1 px, facing right 58 -> 60 of 60; on the 25 test-split examples
    44.9 -> 48.8 mm and 0.591 -> 0.593 (two back views in long dresses fit worse); over all 85
    46.7 -> 44.1 mm. README "Body fit" has the variants tried."""
    landmark_brighten: float = 0.25
    """Where the person's median luminance in MediaPipe's matte is below this
    (``detect.exposure.DARK_PERSON``), also run MediaPipe on the crop brightened by a gamma curve,
    and let that run fill in the landmarks the first one does not see
    (``landmarks.detect_landmarks(brighten_below=...)``); 0: off. MediaPipe misses the legs of a
    person in dark clothes in a dark picture (fit-set person 9: one of eight leg landmarks seen,
    166 px off; brightened, eight, 6 px off) and finds nobody in an underexposed photo
    (``examples/pifu_ryota.png`` at 5 % exposure). On the 60 fit-set people (34 of whom are
    darker than 0.25): PA-MPJPE 39.6 -> 38.6 mm (side views 48.1 -> 46.2), Procrustes IoU
    0.631 -> 0.634, 2D keypoint error 8.0 -> 7.1 px; person 9 87 -> 46 mm, the worst change
    +6.6 mm (person 28). On a second, held-out set of 60 (seed 4) no gain: 44.8 -> 45.2 mm,
    Procrustes IoU 0.608 -> 0.605. Kept for the crop in which MediaPipe alone finds nobody."""
    prior_pose: tuple[tuple[str, tuple[float, float, float]], ...] = (
        ("upperarm01.L", (0.0, 0.3, 0.0)), ("upperarm01.R", (0.0, -0.3, 0.0)),
        ("lowerarm01.L", (-0.25, 0.0, 0.0)), ("lowerarm01.R", (-0.25, 0.0, 0.0)))
    """Rotation vectors (bone, (x, y, z)) the pose prior pulls toward (the fit starts at the rest
    pose); other bones are pulled toward Anny's rest pose (0); empty: everything toward it.
    Anny's rest is an A-pose, arms 45 deg from the body: where the landmarks cannot show an
    arm's abduction (its depth in a side view; a far arm MediaPipe cannot see) a prior centred
    there spreads the arms into depth. Here the upper arms hang 0.3 rad lower and the elbows
    bend 0.25 rad, a relaxed standing person. On the 60 generated fit-set people: side views'
    arm-down error -0.13 +- 0.29 -> -0.01 +- 0.21 rad (mean +- rms), elbows too straight by
    0.21 -> 0.09 rad, PA-MPJPE 52.7 -> 51.1 mm, Procrustes IoU 0.574 -> 0.583 (better in 42 of
    60), at w_pose 0.02; see w_pose for the stronger prior this centre allows."""
    hypotheses: bool = True
    """Also fit with MediaPipe's left/right labels exchanged and keep the better fit."""
    kp_support: int = 64
    """Vertices kept per keypoint of Anny's dense regressor (0.2 mm from the dense one)."""
    sil_vertices: int = 1500
    """Body vertices whose projections the silhouette term checks."""
    occluded_weight: float = 0.3
    """Weight of the 2D reprojection of a keypoint the fitted body itself hides (a body vertex
    projects within ``occlusion_px`` of it and lies ``occlusion_m`` nearer the camera: the far
    arm or leg of a side view, a wrist behind the back; :func:`hidden_keypoints`), recomputed
    every 10 iterations from the second half of the pose stage on; 1: off. MediaPipe's 2D
    landmarks of hidden joints are guesses that it often reports as visible. Chosen a priori and
    measured on the 60 fit-set people (``benchmarks/fit.py``, as a photo is fitted), then on the
    held-out set of 60 (seed 4), full weight -> 0.3: PA-MPJPE 37.4 -> 36.5 mm (side views 43.6 ->
    41.8, front 28.7 -> 29.4, back 37.6 -> 36.1; better in 33, worse in 22 by at most 6.7 mm),
    side / front 1.52 -> 1.42, Procrustes IoU 0.637 -> 0.638; held out 43.4 -> 42.1 mm (side 46.6
    -> 44.6, front 29.9 -> 30.6, back 44.2 -> 43.2; better in 31, worse in 17 by at most 9.5 mm),
    1.56 -> 1.46, IoU 0.607 -> 0.615, facing right in 59 of 60 as before (the label hypotheses
    are compared at full weight, :func:`_full_weight`). The heels count as
    hidden in front and back views too (behind their own foot); sparing the heels and toes from
    the rule was tried after these runs: 37.0 mm / 1.40 / IoU 0.639 and, held out, 42.9 mm /
    1.53 / 0.609 (back views 44.7 mm): worse on the held-out set, not kept."""
    occlusion_px: float = 10.0
    """Radius (px at 512) of the occlusion test of ``occluded_weight``."""
    occlusion_m: float = 0.12
    """How much nearer the camera (m) a body vertex must be to hide a keypoint (more than a limb's
    own thickness in front of its joint)."""
    converged_px: float = 12.0
    """A fit whose mean visible-keypoint residual (px at 512) stays above this is not converged."""


@dataclass
class FitResult:
    """A fitted body with its diagnostics."""

    params: BodyParams
    energies: dict[str, float]
    """Final value of each energy term (after weighting), and 'total'."""
    residuals_px: dict[str, float]
    """2D residual (crop pixels) of each visible keypoint."""
    mean_residual_px: float
    converged: bool
    facing: str
    """'camera' (the person faces the camera within +-90 deg) or 'away'."""
    labels_swapped: bool
    """Whether MediaPipe's left/right labels were exchanged by the winning hypothesis."""
    hypotheses: list[dict] = field(default_factory=list)
    seconds: float = 0.0


def _kp_weights_3d(legs: float, arms: float = 1.0) -> torch.Tensor:
    w = np.full(len(KEYPOINTS), 0.2)
    for k in KEYPOINTS:
        if any(p in k for p in ("knee", "ankle", "toe", "heel")):
            w[_K[k]] = legs
    for k in ("left_elbow", "right_elbow", "left_wrist", "right_wrist"):
        w[_K[k]] = arms
    for k in ("left_shoulder", "right_shoulder", "left_hip", "right_hip"):
        w[_K[k]] = 0.5
    return torch.tensor(w, dtype=torch.float32)


def _yaw_rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ ANNY_TO_CAMERA


def facing_cue(lm: Landmarks, margin: float = 0.04) -> float:
    """+1 where MediaPipe's world landmarks put the nose nearer the camera than the ears by more
    than ``margin`` metres (the face toward the camera), -1 where farther, 0 otherwise or without
    a sure nose and ears. On the 60 fit-set people the ears lie 0.01-0.13 m behind the nose in
    the front views and 0.06-0.16 m in front of it in 16 of 17 back views (the other: 0.01 m
    behind, within the margin); side views spread over -0.09..+0.07; the four real photos
    0.03-0.13."""
    idx = [_K["nose"], _K["left_ear"], _K["right_ear"]]
    if not (lm.visibility[idx] > 0.5).all():
        return 0.0
    d = float(0.5 * (lm.world[idx[1], 2] + lm.world[idx[2], 2]) - lm.world[idx[0], 2])  # z: away from the camera
    return 1.0 if d > margin else -1.0 if d < -margin else 0.0


def initial_yaw(lm: Landmarks) -> float:
    """Facing from the world landmarks: the yaw (about the camera's vertical) that turns the
    person's left (shoulders and hips, right -> left) to where MediaPipe sees it."""
    w = lm.world
    left = (w[_K["left_shoulder"]] - w[_K["right_shoulder"]]) + (w[_K["left_hip"]] - w[_K["right_hip"]])
    if not np.any(left):  # no world landmarks: use the 2D order (facing the camera if left is on the right)
        d = (lm.ndc[_K["left_shoulder"], 0] - lm.ndc[_K["right_shoulder"], 0])
        return 0.0 if d >= 0 else math.pi
    # Ry(a) @ [1, 0, 0] = [cos a, 0, -sin a]
    return math.atan2(-left[2], left[0])


_SWING_LIMBS = ("upperarm01.L", "upperarm01.R", "upperleg01.L", "upperleg01.R")


def hidden_motion_weights(rotation: torch.Tensor, stiffness: float) -> torch.Tensor:
    """(B, J, 3) multipliers of the pose prior (bones ``FIT_BONES``, rotation-vector axes) for a
    body turned by ``rotation`` (B, 3, 3), body -> camera.

    An upper arm or leg swings forward and back about the body's x axis and out to the side about
    its y axis (Anny's local-ref convention). A swing whose motion runs along the camera's line of
    sight moves the limb in depth only, which the landmarks cannot show: seen from the side the
    abduction, from the front or back the forward swing. Their prior weight grows toward
    ``stiffness`` by the square of how much the view hides them (the depth component of the body
    axis the limb moves along: its left-right axis for abduction, its front-back one for the
    swing); every other weight is 1."""
    B = rotation.shape[0]
    m = torch.ones(B, len(FIT_BONES), 3, dtype=rotation.dtype, device=rotation.device)
    if stiffness == 1.0:
        return m
    hide_abduction = rotation[:, 2, 0] ** 2  # the body's left (+x) along the view
    hide_swing = rotation[:, 2, 1] ** 2  # the body's front-back (y) along the view
    for b in _SWING_LIMBS:
        j = FIT_BONES.index(b)
        m[:, j, 0] = 1.0 + (stiffness - 1.0) * hide_swing
        m[:, j, 1] = 1.0 + (stiffness - 1.0) * hide_abduction
    return m


@contextlib.contextmanager
def _full_weight(occ_w: list | None):
    """Every keypoint at full weight while the block runs (``occ_w``: the fit's one-item list of
    the hidden keypoints' weights; None: leave it). The label hypotheses compete on the same
    energy: each one's own hidden keypoints would let a wrong one hide its worst landmarks (a
    back view was turned to face the camera)."""
    if occ_w is None:
        yield
        return
    saved = occ_w[0]
    occ_w[0] = torch.ones_like(saved)
    try:
        yield
    finally:
        occ_w[0] = saved


def hidden_keypoints(kps: torch.Tensor, verts: torch.Tensor, radius_px: float = 10.0,
                     margin_m: float = 0.12) -> torch.Tensor:
    """Which keypoints the body itself hides from the camera: kps (B, K, 3) and body vertices
    (B, n, 3), camera frame -> (B, K) bool, True where a vertex projects within ``radius_px``
    (pixels of a 512 crop) of the keypoint and lies more than ``margin_m`` nearer the camera (a
    limb's own surface lies a few cm in front of its joint; the torso or the other limb in
    front of a far arm lies 15-40 cm). ``FitConfig.occluded_weight`` says why."""
    pk = camera.project(kps) * 256.0  # (B, K, 2) px at 512
    pv = camera.project(verts) * 256.0  # (B, n, 2)
    near = ((pk[:, :, None] - pv[:, None]) ** 2).sum(-1) < radius_px ** 2  # (B, K, n)
    front = verts[:, None, :, 2] < kps[:, :, None, 2] - margin_m
    return (near & front).any(-1)


def _distance_outside(mask: np.ndarray) -> np.ndarray:
    """(S, S) float32: distance (pixels) from each pixel to the person's mask, 0 inside."""
    import cv2

    outside = (mask < 0.5).astype(np.uint8)
    return cv2.distanceTransform(outside, cv2.DIST_L2, 5).astype(np.float32)


def _sil_subset(body: AnnyBody, n: int) -> torch.Tensor:
    # evenly spread over the mesh; the tiny inner parts (eyes, mouth) are included but harmless
    step = max(1, body.n_vertices // n)
    return torch.arange(0, body.n_vertices, step)


def _hypothesis_rows(e: dict[str, torch.Tensor], tot: torch.Tensor) -> list[dict]:
    """Each hypothesis's energies (B,) as a row of FitResult.hypotheses."""
    return [{"labels_swapped": bool(i == 1), "total": round(float(tot[i]), 5),
             **{k: round(float(v[i]), 5) for k, v in e.items()}} for i in range(len(tot))]


@contextlib.contextmanager
def _cpu_threads(device: torch.device, n: int):
    """torch's intra-op threads at most ``n`` while the block runs on the CPU, restored after.

    Why: the fit's tensors are small (a few thousand vertices, 14 bones), so a second thread
    only adds synchronisation. On the 2-core machine the example photo's fit took 1.03-1.16 s
    with one thread against 1.35-1.58 s with two, with bit for bit the same body, and the other
    core is left to what runs beside it (``pipeline.prefetch_body_setup``'s imports)."""
    before = torch.get_num_threads()
    if device.type != "cpu" or before <= n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def fit_body(body: AnnyBody, lm: Landmarks, mask: np.ndarray | None = None, cfg: FitConfig = FitConfig(),
             progress=None) -> FitResult:
    """Fit Anny to landmarks (and optionally a (S, S) person mask of the same crop), on one of
    torch's threads (:func:`_cpu_threads`)."""
    with _cpu_threads(torch.device(body.device), 1):
        return _fit_body(body, lm, mask, cfg, progress)


def _fit_body(body: AnnyBody, lm: Landmarks, mask: np.ndarray | None, cfg: FitConfig, progress) -> FitResult:
    t_start = time.perf_counter()
    hyps = [lm, lm.swapped()] if cfg.hypotheses else [lm]
    B = len(hyps)
    S = lm.size
    px = S / 2.0  # NDC -> pixels
    scale512 = S / 512.0
    dev = body.device

    uv = torch.tensor(np.stack([h.ndc for h in hyps]), dtype=torch.float32, device=dev)  # (B, K, 2)
    vis = torch.tensor(np.stack([h.visibility for h in hyps]), dtype=torch.float32, device=dev)  # (B, K)
    # landmarks MediaPipe is unsure of are its guesses (a leg in the dark, an arm behind the
    # back): they are left out, and the pose prior keeps those limbs standing
    sure = vis > cfg.min_visibility
    vis = torch.where(sure, vis, torch.zeros_like(vis))
    world = torch.tensor(np.stack([h.world for h in hyps]), dtype=torch.float32, device=dev)  # (B, K, 3)
    has_world = bool(np.any(lm.world))
    face_side = facing_cue(lm, cfg.face_cue_m) if has_world else 0.0
    w3 = _kp_weights_3d(cfg.w_kp3d_legs, cfg.w_kp3d_arms).to(dev)[None] * sure.float()  # (B, K)

    # sparse keypoint regressor + silhouette vertices: skin only what the energy looks at
    W = body.kp_weights
    _, top = W.abs().topk(cfg.kp_support, dim=1)
    Wk = torch.zeros_like(W).scatter(1, top, W.gather(1, top))
    Wk = Wk * (W.sum(1, keepdim=True) / Wk.sum(1, keepdim=True))
    kp_vertices = torch.unique(top)
    sil_vertices = _sil_subset(body, cfg.sil_vertices)
    subset = torch.unique(torch.cat([kp_vertices, sil_vertices]))
    pos = {int(v): i for i, v in enumerate(subset.tolist())}
    Wsub = Wk[:, subset]  # (K, S')
    sil_idx = torch.tensor([pos[int(v)] for v in sil_vertices.tolist()])

    dist = None
    if mask is not None:
        d = _distance_outside(np.asarray(mask, np.float32)) / scale512  # pixels at 512
        dist = torch.from_numpy(d)[None, None].to(dev)  # (1, 1, S, S)

    # --- parameters ----------------------------------------------------------------------
    fixed_age = torch.full((B, 1), cfg.age, device=dev)
    phen_logit = torch.zeros(B, len(FIT_PHENOTYPES), device=dev, requires_grad=True)
    prior_rv = dict(cfg.prior_pose)
    mu = torch.tensor([prior_rv.get(b, (0.0, 0.0, 0.0)) for b in FIT_BONES], dtype=torch.float32, device=dev)  # (J, 3)
    # the bones start at the rest pose, not at the prior's centre: started there, 80 iterations
    # left a raised, bent arm short of its landmarks more often (fit set: PA-MPJPE 52.0 vs
    # 51.1 mm, Procrustes IoU 0.578 vs 0.583; back views 55.5 vs 51.3 mm)
    bones = torch.zeros(B, len(FIT_BONES), 3, device=dev, requires_grad=True)
    rot_delta = torch.zeros(B, 3, device=dev, requires_grad=True)
    R0 = torch.tensor(np.stack([_yaw_rotation(initial_yaw(h)) for h in hyps]), dtype=torch.float32, device=dev)
    trans = torch.zeros(B, 3, device=dev)
    bone_ids = [body.bone_index[b] for b in FIT_BONES]

    def phenotype() -> torch.Tensor:
        p = torch.sigmoid(phen_logit)
        cols = {k: p[:, i:i + 1] for i, k in enumerate(FIT_PHENOTYPES)}
        cols["age"] = fixed_age
        return torch.cat([cols[k] for k in PHENOTYPES], dim=1)  # (B, 6)

    def pose_params() -> torch.Tensor:
        roma = import_roma()

        P = torch.eye(4, device=dev).repeat(B, len(body.bone_labels), 1, 1)  # (B, J, 4, 4)
        Rb = roma.rotvec_to_rotmat(bones.reshape(-1, 3)).reshape(B, len(FIT_BONES), 3, 3)
        P = P.clone()
        P[:, bone_ids, :3, :3] = Rb
        return P

    def rotation() -> torch.Tensor:
        roma = import_roma()

        return roma.rotvec_to_rotmat(rot_delta) @ R0  # (B, 3, 3)

    fixed_rest: list = [None]  # the rest shape while the phenotype is not optimised (stage 0)

    def run(t: torch.Tensor):
        """-> keypoints (B, K, 3), silhouette vertices (B, n, 3), camera frame."""
        rest = fixed_rest[0] if fixed_rest[0] is not None else body.rest(phenotype(), subset)  # read vertices only
        v = body.pose_rest(rest, pose_params(), rotation(), t, keypoints=False).vertices  # (B, S', 3)
        kps = torch.einsum("ks,bsd->bkd", Wsub, v)  # (B, K, 3)
        return kps, v[:, sil_idx]

    # --- initial translation: pelvis back-projected at the nominal distance ----------------
    with torch.no_grad():
        kps0, _ = run(torch.zeros(B, 3, device=dev))
        hip = [_K["left_hip"], _K["right_hip"]]
        sh = [_K["left_shoulder"], _K["right_shoulder"]]
        pel_model = kps0[:, hip].mean(1)  # (B, 3)
        pel_uv = uv[:, hip].mean(1)
        # distance from the torso's apparent length (shoulders to hips) vs the model's
        torso_m = (kps0[:, sh].mean(1) - pel_model)[:, :2].norm(dim=-1)
        torso_uv = (uv[:, sh].mean(1) - pel_uv).norm(dim=-1).clamp(min=1e-3)
        z = (camera.FOCAL * torso_m / torso_uv).clamp(1.5, 5.0)
        target = torch.cat([pel_uv * z[:, None] / camera.FOCAL, z[:, None]], dim=1)
        trans = (target - pel_model).clone()
    trans.requires_grad_(True)

    wpose = torch.tensor([_BONE_PRIOR.get(b, 1.0) for b in FIT_BONES], device=dev)[:, None].repeat(1, 3)  # (J, 3)
    i_lowarm = [FIT_BONES.index("lowerarm01.L"), FIT_BONES.index("lowerarm01.R")]
    i_lowleg = [FIT_BONES.index("lowerleg01.L"), FIT_BONES.index("lowerleg01.R")]
    wpose[i_lowarm, 1:] *= cfg.elbow_offaxis

    occ_w = [torch.ones_like(vis)]  # (B, K): the weight of keypoints the body hides (occluded_weight)

    def update_occlusion() -> None:
        with torch.no_grad():
            kps, sv = run(trans)
            hidden = hidden_keypoints(kps, sv, cfg.occlusion_px, cfg.occlusion_m)
            occ_w[0] = torch.where(hidden, torch.full_like(vis, cfg.occluded_weight), torch.ones_like(vis))

    def energies(stage: int) -> dict[str, torch.Tensor]:
        kps, sv = run(trans)
        proj = camera.project(kps)  # (B, K, 2)
        r = (proj - uv).norm(dim=-1) * px / scale512  # (B, K) pixels at 512
        if stage == 0:
            sel = torch.zeros_like(vis)
            sel[:, [_K[k] for k in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]] = 1.0
            wv = vis * sel
        else:
            wv = vis * occ_w[0]
        rho = cfg.sigma_px ** 2 * (torch.sqrt(1.0 + (r / cfg.sigma_px) ** 2) - 1.0)  # pseudo-Huber, px^2
        e = {"kp2d": cfg.w_kp2d * (wv * rho).sum(1) / wv.sum(1).clamp(min=1e-6) / 100.0}
        if has_world and stage > 0:
            hip_i = [_K["left_hip"], _K["right_hip"]]
            a = kps - kps[:, hip_i].mean(1, keepdim=True)
            b = world - world[:, hip_i].mean(1, keepdim=True)
            with torch.no_grad():  # similarity alignment of the landmarks onto the body
                wa = w3[..., None]
                H = (b * wa).transpose(1, 2) @ (a * wa)  # (B, 3, 3)
                U, _, Vt = torch.linalg.svd(H)
                d = torch.sign(torch.linalg.det(U @ Vt))
                D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], 1))
                Ra = (U @ D @ Vt).transpose(1, 2)  # rotates b onto a
                bb = b @ Ra.transpose(1, 2)
                s = (w3 * (bb * a).sum(-1)).sum(1) / (w3 * (bb * bb).sum(-1)).sum(1).clamp(min=1e-9)
                bb = bb * s[:, None, None]
            e["kp3d"] = cfg.w_kp3d * (w3 * ((a - bb) ** 2).sum(-1)).sum(1) / w3.sum(1).clamp(min=1e-6) * 100.0
        if dist is not None and stage == 2:
            q = camera.project(sv)  # (B, n, 2)
            dd = F.grid_sample(dist.expand(B, -1, -1, -1), q[:, :, None, :], align_corners=False,
                               padding_mode="border")[:, 0, :, 0]  # (B, n) px at 512
            # Geman-McClure: a vertex a little outside is pulled in; a limb the mask misses
            # altogether (dark trousers on a dark background) must not fold the body to fit it
            e["sil"] = cfg.w_sil * (dd ** 2 / (dd ** 2 + cfg.sil_sigma_px ** 2)).mean(1)
        if stage > 0:
            with torch.no_grad():
                wp = wpose[None] * hidden_motion_weights(rotation(), cfg.hidden_stiffness)  # (B, J, 3)
            e["pose"] = cfg.w_pose * (wp * (bones - mu) ** 2).sum((1, 2))
            hinge = F.relu(bones[:, i_lowarm, 0]) ** 2 + F.relu(-bones[:, i_lowleg, 0]) ** 2
            e["hinge"] = cfg.w_hinge * hinge.sum(1) * 10.0
            if cfg.w_knee > 0:
                e["knee"] = cfg.w_knee * (F.relu(bones[:, i_lowleg, 0] - cfg.knee_free) / 0.35).pow(2).sum(1)
            e["shape"] = cfg.w_shape * (torch.sigmoid(phen_logit) - 0.5).pow(2).sum(1) * 10.0
        if face_side and cfg.w_face > 0:
            # the face on the side MediaPipe's world landmarks put it (nose in front of the ears):
            # the mirrored, turned-around hypothesis explains every 2D landmark just as well
            ears = kps[:, [_K["left_ear"], _K["right_ear"]], 2].mean(1)
            toward = (ears - kps[:, _K["nose"], 2]) * face_side  # (B,) m, > 0 where it agrees
            e["face"] = cfg.w_face * (F.relu(-toward) / 0.02) ** 2
        up = rotation()[:, :, 2]  # Anny +Z (up) in the camera frame; upright is -y
        e["upright"] = cfg.w_upright * (1.0 + up[:, 1]) * 10.0
        if stage > 0:
            # Balance: a standing person's shoulders are above their feet. Depth is what the
            # photo does not show, and a real camera's pitch and focal length differ from
            # phorhum's, which the fit would otherwise explain by leaning the body forward.
            sh_i = [_K["left_shoulder"], _K["right_shoulder"]]
            an_i = [_K["left_ankle"], _K["right_ankle"]]
            lean = kps[:, sh_i, 2].mean(1) - kps[:, an_i, 2].mean(1)  # (B,) metres toward the camera
            e["balance"] = cfg.w_balance * (lean / 0.1) ** 2
        return e

    stages = [([rot_delta, trans], cfg.steps[0]), ([rot_delta, trans, bones, phen_logit], cfg.steps[1]),
              ([rot_delta, trans, bones, phen_logit], cfg.steps[2] if dist is not None else 0)]
    total_steps = sum(n for _, n in stages)
    done = 0
    hyp_info: list[dict] = []
    chosen = 0  # index into hyps of the hypothesis that is kept
    for si, (ps, n) in enumerate(stages):
        if n == 0:
            continue
        if si == 0:
            with torch.no_grad():
                fixed_rest[0] = body.rest(phenotype(), subset)
        else:
            fixed_rest[0] = None
        if si == 2 and B > 1:
            # Decide the hypothesis before the silhouette stage, with the silhouette scored: the
            # fit the landmarks and the mask explain better goes on alone (the silhouette stage
            # refines, it does not turn a body around; on benchmarks/fit.py's every-3rd set the
            # facing was right as often as when both ran to the end, in 60 % of the stage's time).
            with torch.no_grad(), _full_weight(occ_w):
                e = energies(2)
                tot = sum(e.values())  # (B,)
            chosen = int(torch.argmin(tot))
            hyp_info = _hypothesis_rows(e, tot)
            keep = slice(chosen, chosen + 1)
            B = 1
            uv, vis, world, w3, R0, fixed_age = (x[keep] for x in (uv, vis, world, w3, R0, fixed_age))
            occ_w[0] = occ_w[0][keep]
            phen_logit, bones, rot_delta, trans = (x.detach()[keep].clone().requires_grad_(True)
                                                   for x in (phen_logit, bones, rot_delta, trans))
            ps = [rot_delta, trans, bones, phen_logit]
        opt = Adam(ps, lr=cfg.lr if si else 2 * cfg.lr)
        for it in range(n):
            start = n // 2 if si == 1 else 0  # the hidden keypoints: every 10 iterations from here on
            if cfg.occluded_weight != 1.0 and si > 0 and it >= start and (it - start) % 10 == 0:
                update_occlusion()
            opt.zero_grad()
            e = energies(si)
            sum(e.values()).sum().backward()
            opt.step()
            done += 1
            if progress is not None and done % 20 == 0:
                progress("fit", done, total_steps)

    # --- pick the hypothesis ---------------------------------------------------------------
    with torch.no_grad(), _full_weight(occ_w if B > 1 else None):
        e = energies(2 if dist is not None else 1)
        tot = sum(e.values())  # (B,)
        kps, _ = run(trans)
        r = ((camera.project(kps) - uv).norm(dim=-1) * px)  # (B, K) crop pixels
    best = int(torch.argmin(tot))  # among the hypotheses still running
    if len(hyps) == B:  # no decision was taken before the silhouette stage
        chosen = best
        hyp_info = _hypothesis_rows(e, tot)
    R = rotation()[best].detach().double().cpu().numpy()
    facing_dir = R @ np.array([0.0, -1.0, 0.0])  # Anny faces -Y; camera looks down +z
    facing = "camera" if facing_dir[2] < 0 else "away"
    ph = phenotype()[best].detach().cpu().numpy()
    rv = bones[best].detach().cpu().numpy()
    params = BodyParams(phenotype={k: float(ph[i]) for i, k in enumerate(PHENOTYPES)},
                        bone_rotvecs={b: [float(x) for x in rv[i]] for i, b in enumerate(FIT_BONES)},
                        rotation=R, translation=trans[best].detach().double().cpu().numpy())
    vb = vis[best].cpu().numpy()
    rb = r[best].cpu().numpy()
    residuals = {KEYPOINTS[k]: round(float(rb[k]), 2) for k in range(len(KEYPOINTS)) if vb[k] > 0.5}
    mean_r = float(np.mean(list(residuals.values()))) if residuals else float("inf")
    converged = bool(mean_r <= cfg.converged_px * scale512)
    return FitResult(params=params, energies={**{k: float(v[best]) for k, v in e.items()}, "total": float(tot[best])},
                     residuals_px=residuals, mean_residual_px=mean_r, converged=converged, facing=facing,
                     labels_swapped=bool(chosen == 1), hypotheses=hyp_info, seconds=time.perf_counter() - t_start)
