"""How far a fitted body is from the true one: joint errors, volume IoU, 2D keypoint error."""
from __future__ import annotations

import math

import numpy as np

from .. import camera
from .model import KEYPOINTS

_HIPS = [KEYPOINTS.index("left_hip"), KEYPOINTS.index("right_hip")]


def procrustes(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``src`` (N, 3) after the similarity transform (scale, rotation, translation) that best
    maps it onto ``dst`` (N, 3) in the least-squares sense (Umeyama)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / max((a ** 2).sum(), 1e-12))
    return s * a @ R.T + md


def mpjpe(pred: np.ndarray, true: np.ndarray) -> float:
    """Mean per-joint position error (m) after aligning the hip midpoints: (K, 3) each."""
    p = pred - pred[_HIPS].mean(0)
    t = true - true[_HIPS].mean(0)
    return float(np.linalg.norm(p - t, axis=1).mean())


def pa_mpjpe(pred: np.ndarray, true: np.ndarray) -> float:
    """MPJPE (m) after a similarity Procrustes alignment of ``pred`` onto ``true``."""
    return float(np.linalg.norm(procrustes(pred, true) - true, axis=1).mean())


def keypoint_error_px(pred: np.ndarray, true: np.ndarray, size: int = 512) -> float:
    """Mean 2D distance (pixels of a ``size`` crop) between projected keypoints (K, 3) each."""
    d = (camera.project_np(pred) - camera.project_np(true)) * size / 2.0
    return float(np.linalg.norm(d, axis=1).mean())


def depth_aligned(v_pred: np.ndarray, v_true: np.ndarray) -> np.ndarray:
    """``v_pred`` scaled about the camera centre so its mean depth is that of ``v_true``.

    Under a pinhole camera x -> s x changes nothing in the image: a person twice as tall twice
    as far looks the same. This is the one ambiguity a single photo cannot resolve, so body
    shape and pose are scored after removing it."""
    return v_pred * (float(v_true[:, 2].mean()) / float(v_pred[:, 2].mean()))


def body_iou(v_pred: np.ndarray, v_true: np.ndarray, faces: np.ndarray, n: int = 200_000,
             align: str | bool = False, seed: int = 0) -> float:
    """Volume IoU of two bodies with the same faces, by winding numbers at ``n`` random points
    in the union of their boxes. ``align``: False (as placed), ``"depth"`` (or True: first
    :func:`depth_aligned`) or ``"procrustes"`` (a similarity over corresponding vertices, as
    PA-MPJPE does for joints)."""
    from ..geometry.meshquery import MeshQuery

    if align is True or align == "depth":
        v_pred = depth_aligned(v_pred, v_true)
    elif align == "procrustes":
        v_pred = procrustes(v_pred, v_true)
    lo = np.minimum(v_pred.min(0), v_true.min(0)) - 0.02
    hi = np.maximum(v_pred.max(0), v_true.max(0)) + 0.02
    pts = np.random.default_rng(seed).uniform(lo, hi, (n, 3))
    a = MeshQuery(v_pred, faces).inside(pts)
    b = MeshQuery(v_true, faces).inside(pts)
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / max(union, 1))


def view_class(rotation: np.ndarray, translation: np.ndarray) -> str:
    """'front', 'side' or 'back': the angle between where the body faces and the camera."""
    facing = np.asarray(rotation) @ np.array([0.0, -1.0, 0.0])  # Anny faces -Y
    to_cam = -np.asarray(translation, float)
    facing[1] = to_cam[1] = 0.0
    c = float(facing @ to_cam / max(np.linalg.norm(facing) * np.linalg.norm(to_cam), 1e-9))
    ang = math.degrees(math.acos(max(-1.0, min(1.0, c))))
    return "front" if ang < 45 else "back" if ang > 135 else "side"
