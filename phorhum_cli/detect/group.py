"""Every person in a group photo, one mask each, also when people touch or overlap.

1. MediaPipe's BlazePose person detector (``pose_detection.tflite``, run with LiteRT) looks at the
   whole photo letterboxed to 224 x 224 and at overlapping square tiles of it (so people a few
   hundred pixels tall in a large photo are still seen). Its 2254 outputs are decoded with
   BlazePose's SSD anchors and merged by weighted non-maximum suppression, as MediaPipe does.
   Each detection is a box around the face plus keypoints, of which two matter here: the hip
   centre and a point on the circle around the whole body.
2. From those keypoints comes the person's rotated square region (MediaPipe's ROI: centre at the
   hips, side 2.5 x the body radius); the BlazePose landmark model (``pose_landmark_full.tflite``,
   the one ``mp.solutions.pose`` runs at model_complexity=1) sees only that region and gives 33
   landmarks and a soft segmentation. A second pass uses the ROI from the landmarks' own body
   circle. Running the landmark model directly, rather than ``mp.solutions.pose`` on a crop,
   keeps it on the person the detector found: on a crop with a neighbour in it Pose's own
   detector may pick the neighbour. When the landmarks' nose is far from the detected face the
   model locked on a neighbour and the region is moved under the face; people already found are
   greyed out before the next one is looked at.
3. The union of the people's segmentations is split between them: each pixel goes to the person
   whose own segmentation holds it most firmly, less a penalty for its distance to that person's
   skeleton (line segments between joints). Connected components play no part, so people who
   touch or overlap stay apart. Everyone is then looked at once more with the others greyed out,
   and the masks are split again.
"""
from __future__ import annotations

import importlib.util
import logging
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from . import people as P

log = logging.getLogger(__name__)

_DET = 224
"""Side of the person detector's input, pixels."""
_LM = 256
"""Side of the landmark model's input, pixels."""
_STRIDES = (8, 16, 32, 32, 32)
"""BlazePose detector's SSD layers (MediaPipe's ssd_anchors_calculator options for pose)."""
_NMS_IOU = 0.3
"""Face boxes overlapping more than this are one detection (MediaPipe's pose graph value)."""
_CANDIDATE_SCORE = 0.3
"""Detections below this are noise and are not even reported as skipped."""
_ROI_SCALE = 1.25
"""The ROI's side is this times the body circle's diameter (MediaPipe's value)."""

# Skeleton used to split overlapping masks: (a, b) landmark pairs.
_TORSO = ((P.L_SHOULDER, P.R_SHOULDER), (P.L_HIP, P.R_HIP), (P.L_SHOULDER, P.L_HIP),
          (P.R_SHOULDER, P.R_HIP), (P.L_SHOULDER, P.R_HIP), (P.R_SHOULDER, P.L_HIP),
          (P.NOSE, P.L_SHOULDER), (P.NOSE, P.R_SHOULDER), (P.L_EAR, P.R_EAR), (P.NOSE, P.L_EAR),
          (P.NOSE, P.R_EAR))
_LIMBS = ((11, 13), (13, 15), (15, 19), (12, 14), (14, 16), (16, 20), (23, 25), (25, 27), (27, 31),
          (27, 29), (24, 26), (26, 28), (28, 32), (28, 30))


@dataclass(frozen=True)
class GroupConfig:
    """Thresholds for keeping a detected person."""

    min_score: float = 0.5
    """Detector confidence below which a person is skipped (MediaPipe's default, 0.5)."""
    min_height: float = 64.0
    """Persons whose box is shorter than this, in photo pixels, are skipped."""
    min_visible: float = 0.5
    """Share of a person's 33 landmarks that must lie inside the photo; fewer means the person is
    cut by the image border and is skipped."""

    def __post_init__(self):
        if not 0.0 <= self.min_score <= 1.0:
            raise ConfigError(f"--min-score {self.min_score} must be in [0, 1]")
        if self.min_height < 0:
            raise ConfigError(f"--min-height {self.min_height} must be at least 0 pixels")
        if not 0.0 <= self.min_visible <= 1.0:
            raise ConfigError(f"--min-visible {self.min_visible} must be in [0, 1]")


@dataclass
class Skipped:
    """A person the detector saw but the thresholds dropped."""

    box: tuple[float, float, float, float]
    """(x0, y0, x1, y1) in photo pixels: the person's box, or the detector's box around the face for a
    low-confidence detection."""
    score: float
    """The person detector's confidence in [0, 1]."""
    reason: str
    """One line: what was wrong, with the threshold."""


@dataclass
class GroupResult:
    """People found in a photo, left to right, and the ones skipped with why."""

    people: list[P.Person]
    skipped: list[Skipped] = field(default_factory=list)


def available() -> bool:
    """True when LiteRT and MediaPipe's model files are installed."""
    if importlib.util.find_spec("ai_edge_litert") is None:
        return False
    try:
        return _model_path("pose_detection").exists() and _model_path("pose_landmark").exists()
    except ImportError:
        return False


def _model_path(kind: str) -> Path:
    spec = importlib.util.find_spec("mediapipe")
    if spec is None or spec.origin is None:
        raise ImportError("mediapipe is not installed")
    root = Path(spec.origin).parent / "modules"
    if kind == "pose_detection":
        return root / "pose_detection" / "pose_detection.tflite"
    return root / "pose_landmark" / "pose_landmark_full.tflite"


@lru_cache(maxsize=None)
def _interpreter(kind: str):
    import os

    from ai_edge_litert.interpreter import Interpreter

    with P._quiet_native_stderr():
        it = Interpreter(model_path=str(_model_path(kind)), num_threads=min(4, os.cpu_count() or 1))
        it.allocate_tensors()
    return it


def _run(kind: str, x: np.ndarray) -> list[np.ndarray]:
    it = _interpreter(kind)
    it.set_tensor(it.get_input_details()[0]["index"], x)
    it.invoke()
    return [it.get_tensor(d["index"]) for d in it.get_output_details()]


@lru_cache(maxsize=1)
def ssd_anchors() -> np.ndarray:
    """Return BlazePose's 2254 anchor centres: (2254, 2) float, x and y in [0, 1] of the input.

    Layers with the same stride share one grid; each layer puts two anchors (aspect ratio 1 and
    the interpolated scale) on each cell; the anchor size is fixed at 1, so only centres matter.
    """
    centres = []
    i = 0
    while i < len(_STRIDES):
        j = i
        while j < len(_STRIDES) and _STRIDES[j] == _STRIDES[i]:
            j += 1
        n = math.ceil(_DET / _STRIDES[i])
        per_cell = 2 * (j - i)
        ys, xs = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
        cell = np.stack([xs.ravel(), ys.ravel()], axis=1)  # (n*n, 2)
        centres.append(np.repeat(cell, per_cell, axis=0))
        i = j
    return np.concatenate(centres).astype(np.float64)  # (2254, 2)


def _detect_window(image_rgb: np.ndarray, window: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Run the detector on the square ``window`` (x0, y0, side) of the photo, letterboxed.

    Returns (scores (N,), boxes+keypoints (N, 12) in photo pixels: x0, y0, x1, y1 of the face box,
    then (x, y) of hip centre, body circle point, shoulder centre, upper-body circle point).
    """
    import cv2

    x0, y0, side = window
    H, W = image_rgb.shape[:2]
    sub = image_rgb[max(0, y0):min(H, y0 + side), max(0, x0):min(W, x0 + side)]
    h, w = sub.shape[:2]
    s = _DET / max(h, w)
    rw, rh = max(1, round(w * s)), max(1, round(h * s))
    small = cv2.resize(sub, (rw, rh), interpolation=cv2.INTER_AREA)
    px, py = (_DET - rw) // 2, (_DET - rh) // 2
    canvas = np.zeros((_DET, _DET, 3), np.float32) - 1.0
    canvas[py:py + rh, px:px + rw] = small.astype(np.float32) / 127.5 - 1.0
    raw, logits = _run("pose_detection", canvas[None])
    raw, logits = raw[0].astype(np.float64), logits[0, :, 0].astype(np.float64)  # (2254, 12), (2254,)
    scores = 1.0 / (1.0 + np.exp(-np.clip(logits, -100, 100)))
    keep = scores >= _CANDIDATE_SCORE
    raw, scores = raw[keep], scores[keep]
    a = ssd_anchors()[keep]  # (N, 2)
    cx, cy = raw[:, 0] / _DET + a[:, 0], raw[:, 1] / _DET + a[:, 1]
    bw, bh = raw[:, 2] / _DET, raw[:, 3] / _DET
    kp = raw[:, 4:12].reshape(-1, 4, 2) / _DET + a[:, None, :]  # (N, 4, 2)
    out = np.concatenate([np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], 1).reshape(-1, 2, 2),
                          kp], axis=1)  # (N, 6, 2), letterbox units
    out = (out * _DET - np.array([px, py])) / s + np.array([max(0, x0), max(0, y0)])
    return scores, out.reshape(-1, 12)


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    ix = np.clip(np.minimum(box[2], boxes[:, 2]) - np.maximum(box[0], boxes[:, 0]), 0, None)
    iy = np.clip(np.minimum(box[3], boxes[:, 3]) - np.maximum(box[1], boxes[:, 1]), 0, None)
    inter = ix * iy
    area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])  # noqa: E731
    return inter / np.maximum(area(box) + area(boxes) - inter, 1e-9)


def weighted_nms(scores: np.ndarray, dets: np.ndarray, iou: float = _NMS_IOU) -> tuple[np.ndarray, np.ndarray]:
    """Merge overlapping detections, MediaPipe's WEIGHTED algorithm: -> (scores (M,), dets (M, 12)).

    The best-scoring detection takes every one whose face box overlaps it by more than ``iou``;
    their coordinates are averaged with the scores as weights, the best score is kept.
    """
    order = np.argsort(-scores)
    scores, dets = scores[order], dets[order]
    alive = np.ones(len(scores), bool)
    out_s, out_d = [], []
    for i in range(len(scores)):
        if not alive[i]:
            continue
        group = alive & (_iou(dets[i, :4], dets[:, :4]) > iou)
        group[i] = True
        w = scores[group]
        out_s.append(scores[i])
        out_d.append((dets[group] * w[:, None]).sum(0) / w.sum())
        alive &= ~group
    if not out_s:
        return np.zeros(0), np.zeros((0, 12))
    return np.array(out_s), np.stack(out_d)


def _windows(H: int, W: int) -> list[tuple[int, int, int]]:
    """Square windows (x0, y0, side) the detector looks at: the whole photo letterboxed, tiles of
    the short side for a wide or tall photo, and tiles of half the short side for a large photo,
    overlapping by half a tile, so that people down to about a fifth of the photo's height are seen."""
    wins = [(0, 0, max(H, W))]
    sides = []
    if max(H, W) > 1.3 * min(H, W):
        sides.append(min(H, W))
    if min(H, W) >= 1440:
        sides.append(min(H, W) // 2)
    for side in sides:
        step = side // 2
        xs = list(range(0, W - side + 1, step))
        ys = list(range(0, H - side + 1, step))
        if xs[-1] + side < W:
            xs.append(W - side)
        if ys[-1] + side < H:
            ys.append(H - side)
        wins += [(x, y, side) for y in ys for x in xs]
    return wins


def detect_candidates(image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return every person-detector hit: (scores (M,), dets (M, 12) photo pixels), best first.

    Detections are merged by weighted NMS inside each window; across windows the best-scoring
    one among those whose window holds the person's whole body circle wins (a tile that cuts a
    body gives worse keypoints).
    """
    H, W = image_rgb.shape[:2]
    keys, all_s, all_d = [], [], []
    for win in _windows(H, W):
        s, d = weighted_nms(*_detect_window(image_rgb, win))
        x0, y0, side = win
        r = np.hypot(*(d[:, 6:8] - d[:, 4:6]).T)
        # Only the window's edges inside the photo can cut a body.
        lx, ly = (x0 if x0 > 0 else -np.inf), (y0 if y0 > 0 else -np.inf)
        hx, hy = (x0 + side if x0 + side < W else np.inf), (y0 + side if y0 + side < H else np.inf)
        # The body circle is as wide as it is tall; a standing body is about half as wide.
        whole = ((d[:, 4] - 0.5 * r >= lx) & (d[:, 4] + 0.5 * r <= hx) & (d[:, 5] - r >= ly - 2)
                 & (d[:, 5] + r <= hy + 2))
        keys += [(not w, -sc) for w, sc in zip(whole, s)]
        all_s.append(s)
        all_d.append(d)
    if not keys:
        return np.zeros(0), np.zeros((0, 12))
    scores, dets = np.concatenate(all_s), np.concatenate(all_d)
    order = sorted(range(len(keys)), key=lambda i: keys[i])
    kept: list[int] = []
    for i in order:
        if all(_iou(dets[i, :4], dets[[k], :4])[0] <= _NMS_IOU for k in kept):
            kept.append(i)
    kept.sort(key=lambda i: -scores[i])
    return scores[kept], dets[kept]


def _roi(hip: np.ndarray, circle: np.ndarray) -> tuple[np.ndarray, float, float]:
    """MediaPipe's ROI from hip centre and body circle point: -> (centre (2,), side, angle rad)."""
    d = circle - hip
    side = 2.0 * float(np.hypot(*d)) * _ROI_SCALE
    angle = math.pi / 2 - math.atan2(-d[1], d[0])
    angle = (angle + math.pi) % (2 * math.pi) - math.pi
    return hip.astype(np.float64), max(side, 8.0), angle


def _roi_matrix(centre: np.ndarray, side: float, angle: float) -> np.ndarray:
    """(2, 3) affine from landmark-model input pixels to photo pixels."""
    c, s = math.cos(angle), math.sin(angle)
    k = side / _LM
    R = np.array([[c, -s], [s, c]]) * k
    return np.concatenate([R, (centre - R @ np.array([_LM / 2, _LM / 2]))[:, None]], axis=1)


def _landmarks(image_rgb: np.ndarray, centre: np.ndarray, side: float, angle: float):
    """Run the landmark model on one ROI.

    Returns (landmarks (39, 4): x, y photo pixels, z, visibility; pose flag in [0, 1];
    segmentation (256, 256) float32 in [0, 1]; (2, 3) ROI -> photo affine).
    """
    import cv2

    M = _roi_matrix(centre, side, angle)
    roi = cv2.warpAffine(image_rgb, M, (_LM, _LM), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    lm_raw, flag, seg, _heat, _world = _run("pose_landmark", (roi.astype(np.float32) / 255.0)[None])
    lm_raw = lm_raw.reshape(39, 5).astype(np.float64)  # x, y, z, visibility logit, presence logit
    xy = lm_raw[:, :2] @ M[:, :2].T + M[:, 2]
    vis = 1.0 / (1.0 + np.exp(-lm_raw[:, 3]))
    lm = np.concatenate([xy, lm_raw[:, 2:3] * side / _LM, vis[:, None]], axis=1)  # (39, 4)
    seg = 1.0 / (1.0 + np.exp(-np.clip(seg[0, :, :, 0], -50, 50).astype(np.float32)))
    return lm, float(np.ravel(flag)[0]), seg, M


def skeleton_distance(lm: np.ndarray, shape: tuple[int, int], origin: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Distance of every pixel of a (h, w) window at ``origin`` (x, y) to a person's skeleton
    (torso, head and the limbs it sees), pixels: (h, w) float32."""
    import cv2

    h, w = shape
    canvas = np.full((h, w), 255, np.uint8)
    ox, oy = origin
    for i, j in _TORSO + _LIMBS:
        if (i, j) in _LIMBS and min(lm[i, 3], lm[j, 3]) < 0.3:
            continue  # a hidden limb lies over whoever hides it
        a = np.clip(np.round(lm[i, :2] - (ox, oy)), -1e5, 1e5).astype(int)
        b = np.clip(np.round(lm[j, :2] - (ox, oy)), -1e5, 1e5).astype(int)
        cv2.line(canvas, tuple(int(v) for v in a), tuple(int(v) for v in b), 0, 1)
    if canvas.min() > 0:
        return np.full((h, w), np.inf, np.float32)
    return cv2.distanceTransform(canvas, cv2.DIST_L2, 5)


_SKELETON_WEIGHT = 0.3
"""How much being a body radius away from a person's skeleton lowers their claim on a pixel,
against their own segmentation's value in [0, 1]."""


def split_masks(soft: list[np.ndarray], landmarks: list[np.ndarray]) -> list[np.ndarray]:
    """Split the union of people's soft masks so that each pixel belongs to one person.

    soft : per person (H, W) float32 in [0, 1], its own segmentation (the landmark model segments
        the person it looks at firmly, neighbours in its region faintly and in patches).
    landmarks : per person (39, 4) photo pixels (33 body landmarks, then hip centre and body
        circle point).
    Returns per person (H, W) float32: the union's value where the pixel is that person's.
    Each person claims a pixel with its own segmentation's value less ``_SKELETON_WEIGHT`` times
    the pixel's distance to its skeleton in body radii (capped at 1); the strongest claim wins.
    """
    n = len(soft)
    if n == 0:
        return []
    union = np.max(np.stack(soft), axis=0)  # (H, W)
    ys, xs = np.nonzero(union > 0.05)
    if len(xs) == 0:
        return [np.zeros_like(union) for _ in soft]
    u = union[ys, xs]
    x0, y0 = int(xs.min()), int(ys.min())
    shape = (int(ys.max()) - y0 + 1, int(xs.max()) - x0 + 1)
    claim = np.empty((n, len(xs)), np.float32)
    for k, (s, lm) in enumerate(zip(soft, landmarks)):
        v = s[ys, xs]
        if n == 1:
            claim[k] = v
            continue
        radius = max(float(np.hypot(*(lm[34, :2] - lm[33, :2]))), 1.0)
        d = skeleton_distance(lm, shape, (x0, y0))[ys - y0, xs - x0] / radius
        claim[k] = np.where(v > 0.05, v - _SKELETON_WEIGHT * np.minimum(d, 1.0), -np.inf)
    owner = np.argmax(claim, axis=0)
    out = []
    for k in range(n):
        m = np.zeros_like(union)
        sel = owner == k
        m[ys[sel], xs[sel]] = u[sel]
        out.append(m)
    return out


def _main_parts(mask: np.ndarray) -> np.ndarray:
    """Drop specks: keep the mask's parts at least 5 % the size of its largest one (someone in
    front can cut a person in two, so not only the largest)."""
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 0.5).astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask
    area = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = area >= 0.05 * area.max()
    near = cv2.dilate(keep[labels].astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return np.where(near, mask, 0.0).astype(np.float32)


def _face_in(lm: np.ndarray, det: np.ndarray) -> bool:
    """True when the landmarks' nose is near the detection's box centre (within 0.3 body radii):
    the landmark model looks at the person the detector found, not at a neighbour."""
    c = 0.5 * (det[:2] + det[2:4])
    radius = float(np.hypot(*(det[6:8] - det[4:6])))
    return bool(np.hypot(*(lm[P.NOSE, :2] - c)) < 0.3 * radius)


def _same_person(a: np.ndarray, b: np.ndarray) -> bool:
    """Two landmark sets (39, 4) on the same body (a duplicate detection): hip centres and
    shoulder centres within a fifth of the body radius."""
    radius = max(float(np.hypot(*(a[34, :2] - a[33, :2]))), 1.0)
    hips = np.hypot(*(a[33, :2] - b[33, :2]))
    sh = np.hypot(*(0.5 * (a[11, :2] + a[12, :2]) - 0.5 * (b[11, :2] + b[12, :2])))
    return bool(hips < 0.2 * radius and sh < 0.2 * radius)


def _look(image_rgb: np.ndarray, det: np.ndarray):
    """Landmarks of the person behind one detection (12,): -> (landmarks (39, 4), seg (256, 256),
    ROI affine (2, 3)), or None when the landmark model sees no body or only a neighbour."""
    kp = det[4:].reshape(4, 2)
    lm, flag, seg, M = _landmarks(image_rgb, *_roi(kp[0], kp[1]))
    if flag >= 0.5 and not _face_in(lm, det):
        # The landmark model locked on a neighbour: the detector's hip keypoint lies between
        # two people. Look again with the hips straight below the detected face (upright).
        c = 0.5 * (det[:2] + det[2:4])
        r = float(np.hypot(*(kp[1] - kp[0])))
        hip = np.array([c[0], c[1] + float(np.hypot(*(kp[0] - c)))])
        lm, flag, seg, M = _landmarks(image_rgb, *_roi(hip, hip - np.array([0.0, r])))
        if not _face_in(lm, det):
            return None
    if flag < 0.5:
        return None  # no body there: detector noise, not a person
    # Second pass, MediaPipe's tracking ROI: from the landmarks' own hip centre and body circle.
    lm2, flag2, seg2, M2 = _landmarks(image_rgb, *_roi(lm[33, :2], lm[34, :2]))
    if flag2 >= 0.5 and _face_in(lm2, det):
        return lm2, seg2, M2
    return lm, seg, M


_GREY = 127
"""Value that hides people already found from the landmark model (MediaPipe's padding grey)."""


def detect_group(image_rgb: np.ndarray, config: GroupConfig = GroupConfig()) -> GroupResult:
    """Return every person in ``image_rgb`` (H, W, 3) uint8, left to right, with one mask each,
    and the detections that ``config``'s thresholds skipped (with the reason).

    Detections are visited best first; each person found is greyed out (the firm core of their
    segmentation) before the next is looked at, so the landmark model cannot lock on them again.
    Once everyone is found and the masks are split, each person is looked at once more with
    everybody else greyed out, and the masks are split again.

    A dark photo (median luminance below ``exposure.DARK_PERSON``) is looked at brightened
    (``exposure.brightened``): at 10 % of its exposure a group of four lost one person, at 5 %
    all of them. Only the models see the brightened pixels; boxes, landmarks and masks are the
    photo's.
    """
    import cv2

    from .exposure import DARK_PERSON, brightened, person_luminance

    H, W = image_rgb.shape[:2]
    lum = person_luminance(image_rgb, None)
    if lum < DARK_PERSON:
        image_rgb = brightened(image_rgb, lum)
    warp = lambda seg, M: cv2.warpAffine(seg, M, (W, H), flags=cv2.INTER_LINEAR,  # noqa: E731
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    kernel = np.ones((5, 5), np.uint8)
    with P._quiet_native_stderr():
        scores, dets = detect_candidates(image_rgb)
        work = image_rgb.copy()
        found = []  # (score, detection (12,), landmarks (39, 4), soft mask (H, W))
        skipped: list[Skipped] = []
        low = []  # (score, landmarks, face box): persons the detector is unsure of
        for score, det in zip(scores, dets):
            face = tuple(float(v) for v in det[:4])
            got = _look(work, det)
            if got is None:
                continue
            lm, seg, M = got
            if score < config.min_score:
                low.append((float(score), lm, face))
                continue
            if any(_same_person(lm, f[2]) for f in found):
                continue
            soft = warp(seg, M)
            found.append((float(score), det, lm, soft))
            work[cv2.erode((soft > 0.8).astype(np.uint8), kernel, iterations=2) > 0] = _GREY
        for score, lm, face in low:
            if not any(_same_person(lm, f[2]) for f in found):
                skipped.append(Skipped(face, score, f"low confidence: score {score:.2f} < --min-score "
                                                    f"{config.min_score:g}"))

        masks = split_masks([f[3] for f in found], [f[2] for f in found])
        if len(found) > 1:
            refined = []
            for k, (score, det, lm, soft) in enumerate(found):
                others = np.max(np.stack([m for j, m in enumerate(masks) if j != k]), axis=0) > 0.5
                others = cv2.dilate(others.astype(np.uint8), kernel) > 0
                work = image_rgb.copy()
                work[others & ~(masks[k] > 0.5)] = _GREY
                lm2, flag2, seg2, M2 = _landmarks(work, *_roi(lm[33, :2], lm[34, :2]))
                radius = max(float(np.hypot(*(lm[34, :2] - lm[33, :2]))), 1.0)
                if flag2 >= 0.5 and np.hypot(*(lm2[P.NOSE, :2] - lm[P.NOSE, :2])) < 0.3 * radius:
                    lm, soft = lm2, warp(seg2, M2)
                refined.append((score, det, lm, soft))
            found = refined
            masks = split_masks([f[3] for f in found], [f[2] for f in found])
        people: list[P.Person] = []
        for (score, _, lm, _), mask in zip(found, masks):
            lm33 = lm[:33]
            mask = _main_parts(mask)
            box = P._box_of(mask > 0.5)
            if box is None:
                continue
            p = P.Person(box=box, score=score, mask=mask, landmarks=lm33, method="blazepose-litert")
            inside = (lm33[:, 0] >= 0) & (lm33[:, 0] < W) & (lm33[:, 1] >= 0) & (lm33[:, 1] < H)
            share = float(inside.mean())
            x0, y0, x1, y1 = p.box
            if y1 - y0 < config.min_height:
                skipped.append(Skipped(p.box, score, f"too small: {y1 - y0:.0f} px tall < --min-height "
                                                     f"{config.min_height:g}"))
            elif share < config.min_visible:
                skipped.append(Skipped(p.box, score, f"cut by the image border: {100 * share:.0f} % of the "
                                                     f"body inside < --min-visible {config.min_visible:g}"))
            else:
                people.append(p)
    people.sort(key=lambda p: 0.5 * (p.box[0] + p.box[2]))
    skipped.sort(key=lambda s: s.box[0])
    for s in skipped:
        log.info("skipped a person at (%.0f, %.0f): %s", s.box[0], s.box[1], s.reason)
    return GroupResult(people=people, skipped=skipped)
