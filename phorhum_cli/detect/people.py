"""Find people in a photo: boxes, soft silhouettes and body landmarks.

MediaPipe Pose (BlazePose, with its segmentation head) is the detector. For several people,
``detect.group`` runs BlazePose's own person detector over the whole photo with LiteRT and splits
the people's masks by their skeletons (people who touch or overlap stay apart); without LiteRT
it falls back to selfie segmentation split into connected components, with Pose inside each.
OpenCV's HOG pedestrian detector is the fallback when MediaPipe cannot be imported (boxes only).
"""
from __future__ import annotations

import logging
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from ..io.native import quiet_native_stderr as _quiet_native_stderr

log = logging.getLogger(__name__)

# BlazePose landmark indices (33 points).
NOSE, L_EYE, R_EYE = 0, 2, 5
L_EAR, R_EAR = 7, 8
L_SHOULDER, R_SHOULDER = 11, 12
L_HIP, R_HIP = 23, 24
L_KNEE, R_KNEE = 25, 26
L_ANKLE, R_ANKLE = 27, 28
L_HEEL, R_HEEL, L_FOOT, R_FOOT = 29, 30, 31, 32

VISIBLE = 0.5
"""Landmark visibility above which a joint counts as seen inside the photo."""


@dataclass
class Person:
    """One person found in a photo (pixel coordinates of that photo)."""

    box: tuple[float, float, float, float]
    """(x0, y0, x1, y1) of the visible person, pixels; x1, y1 exclusive."""
    score: float
    """Detection confidence in [0, 1]."""
    mask: np.ndarray | None = None
    """(h, w) float32 in [0, 1]: this person's silhouette over the whole photo, or None; at the
    photo's resolution (H, W) or, for a photo larger than ``DETECT_MAX_SIDE``, at the reduced one
    detection ran at (same aspect; ``crop.crop_from_person`` resizes it)."""
    landmarks: np.ndarray | None = None
    """(33, 4) float: x, y (pixels), z (relative), visibility per BlazePose landmark, or None."""
    method: str = "mediapipe-pose"
    """Which detector found the person."""
    extra: dict = field(default_factory=dict)


def _mp():
    import os

    # MediaPipe's C++ side logs through glog/absl to stderr; keep it to errors.
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    _defer_pyplot()
    import mediapipe as mp  # heavy: only when detecting

    return mp


def _defer_pyplot() -> None:
    """Put stand-ins for ``matplotlib`` and ``matplotlib.pyplot`` into ``sys.modules`` unless
    matplotlib is imported already: the first attribute read through either (a submodule import
    reads the package's ``__path__``) imports the real package (and pyplot, where that was
    asked for), which then replace them.

    Why: ``import mediapipe`` imports ``mediapipe.solutions.drawing_utils``, which imports
    pyplot for a plotting helper phorhum never calls; pyplot (its fonts, backends and text
    layout) took 0.6 s of every process that detects a person, a tenth of a reconstruction's
    start-up, and the package itself (rcsetup, colors, pyparsing) another 0.25-0.5 s beside
    the body set-up's thread. (The stdlib's ``importlib.util.LazyLoader`` does not help: on
    Python 3.11 the ``import matplotlib.pyplot as plt`` statement itself reads the lazy module's
    ``__spec__``, which runs it.)"""
    import importlib
    import importlib.util
    import sys
    import types

    pkg, name = "matplotlib", "matplotlib.pyplot"
    if pkg in sys.modules or name in sys.modules:
        return
    try:
        spec = importlib.util.find_spec(pkg)  # a top-level find_spec imports nothing
    except (ImportError, ValueError):  # no matplotlib: mediapipe's own import will say so
        return
    if spec is None:
        return

    def load(which: str):
        for m in (name, pkg):
            if isinstance(sys.modules.get(m), _Deferred):
                del sys.modules[m]
        return importlib.import_module(which)

    class _Deferred(types.ModuleType):
        def __getattr__(self, attr: str):
            if self.__name__ == pkg and attr == "pyplot" and isinstance(sys.modules.get(name), _Deferred):
                return sys.modules[name]  # `import matplotlib.pyplot as plt` binds the stand-in
            return getattr(load(self.__name__), attr)

    root, plt = _Deferred(pkg), _Deferred(name)
    root.__spec__ = spec
    plt.__spec__ = importlib.machinery.ModuleSpec(name, None)  # read by the import statement
    sys.modules[pkg], sys.modules[name] = root, plt


_POSE_LOCK = threading.Lock()
_POSE: list = []
"""The process's one MediaPipe Pose graph (see :func:`pose_graph`), once built."""


@contextmanager
def pose_graph(mp):
    """The process's MediaPipe Pose (static images, segmentation on, ``model_complexity=1``),
    held under a lock for the ``with`` block; built on first use and kept for the process.

    Why one: detection and the body fit's landmarks ran the same graph settings in two ``Pose``
    objects, and a graph's first ``process`` call builds it (TFLite's XNNPACK delegate packs and
    copies the weights of the detector and the landmark model): 0.12-0.2 s of CPU time and
    15-34k page faults each, the largest share of the detection process's system time
    (``body.detection``). With ``static_image_mode`` every call is independent of the one before
    (no tracking, no segmentation smoothing), so the results are the same
    (``tests/detect/test_people.py`` compares them with fresh graphs')."""
    with _POSE_LOCK:
        if not _POSE:
            _POSE.append(mp.solutions.pose.Pose(static_image_mode=True, enable_segmentation=True,
                                                model_complexity=1, min_detection_confidence=0.5))
        yield _POSE[0]


def _box_of(mask: np.ndarray) -> tuple[float, float, float, float] | None:
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)


def _largest_component(binary: np.ndarray, min_area: int) -> np.ndarray | None:
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary.astype(np.uint8), connectivity=8)
    if n <= 1:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < min_area:
        return None
    return labels == k


def _pose(image_rgb: np.ndarray, pose) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Run a MediaPipe Pose object: -> (landmarks (33, 4) in pixels or None, mask (H, W) or None)."""
    H, W = image_rgb.shape[:2]
    res = pose.process(np.ascontiguousarray(image_rgb))
    if res.pose_landmarks is None:
        return None, None
    lm = np.array([[p.x * W, p.y * H, p.z * W, p.visibility] for p in res.pose_landmarks.landmark],
                  dtype=np.float64)  # (33, 4)
    mask = None if res.segmentation_mask is None else np.asarray(res.segmentation_mask, np.float32)
    return lm, mask


def _pose_brightened(image_rgb: np.ndarray, pose, lm: np.ndarray | None,
                     mask: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """:func:`_pose`'s result, completed where the person (or, when Pose found nobody, the whole
    photo) is darker than ``exposure.DARK_PERSON`` by Pose's result on the photo brightened by
    ``exposure.brightened``: in a dark photo Pose misses the legs of a person in dark clothes, or
    the person altogether. The brightened run only fills in the landmarks the first one does not
    see (visibility below ``VISIBLE``; all of them when it found nobody), and its matte is joined
    with the first one's."""
    from .exposure import DARK_PERSON, brightened, person_luminance

    lum = person_luminance(image_rgb, mask)
    if lum >= DARK_PERSON:
        return lm, mask
    lm_b, mask_b = _pose(brightened(image_rgb, lum), pose)
    if lm_b is None:
        return lm, mask
    if lm is not None:
        keep = (lm[:, 3] > VISIBLE) | (lm[:, 3] >= lm_b[:, 3])
        lm_b = np.where(keep[:, None], lm, lm_b)
    if mask is not None and mask_b is not None:
        mask_b = np.maximum(mask, mask_b)
    return lm_b, mask_b


def _person_from_pose(lm: np.ndarray, mask: np.ndarray | None, H: int, W: int,
                      mask_threshold: float = 0.5) -> Person | None:
    """Combine landmarks and the soft mask into a Person; None if neither is usable."""
    box = None
    if mask is not None:
        comp = _largest_component(mask > mask_threshold, min_area=max(64, H * W // 2000))
        if comp is not None:
            mask = np.where(comp, mask, 0.0).astype(np.float32)
            box = _box_of(comp)
    if box is None:
        seen = lm[lm[:, 3] > VISIBLE]
        if len(seen) < 4:
            return None
        x0, y0 = seen[:, 0].min(), seen[:, 1].min()
        x1, y1 = seen[:, 0].max(), seen[:, 1].max()
        pad = 0.1 * max(x1 - x0, y1 - y0)
        box = (max(0.0, x0 - pad), max(0.0, y0 - 2 * pad), min(float(W), x1 + pad), min(float(H), y1 + pad))
    score = float(np.mean(lm[:, 3]))
    return Person(box=box, score=score, mask=mask, landmarks=lm)


def _hog_people(image_rgb: np.ndarray) -> list[Person]:
    import cv2

    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    H, W = image_rgb.shape[:2]
    scale = min(1.0, 800.0 / max(H, W))
    small = cv2.resize(image_rgb, (int(W * scale), int(H * scale))) if scale < 1 else image_rgb
    rects, weights = hog.detectMultiScale(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY), winStride=(8, 8),
                                          padding=(8, 8), scale=1.05)
    people = []
    for (x, y, w, h), s in zip(rects, np.ravel(weights)):
        box = (x / scale, y / scale, (x + w) / scale, (y + h) / scale)
        people.append(Person(box=box, score=float(min(1.0, s / 2.0)), method="opencv-hog"))
    people.sort(key=lambda p: -(p.box[2] - p.box[0]) * (p.box[3] - p.box[1]))
    return people


def detector_matte(image_rgb: np.ndarray, side: int = 512) -> np.ndarray | None:
    """MediaPipe's soft segmentation of the most prominent person in a square picture (R, R, 3)
    uint8, found and refined as ``reconstruct`` finds a photo's (the picture scaled to ``side``²
    first, as the body fit sees it): -> (R, R) float32 in [0, 1], or None where nobody is found."""
    import cv2

    from .matte import refine_matte

    R = image_rgb.shape[0]
    big = cv2.resize(image_rgb, (side, side), interpolation=cv2.INTER_LINEAR)
    people = detect_people(big)
    if not people or people[0].mask is None:
        return None
    m = refine_matte(big, people[0].mask)  # as crop_from_person refines a photo's
    return np.clip(cv2.resize(m, (R, R), interpolation=cv2.INTER_AREA), 0.0, 1.0).astype(np.float32)


def detect_people(image_rgb: np.ndarray, multi: bool = False) -> list[Person]:
    """Return the people in ``image_rgb`` (H, W, 3) uint8, largest first; [] if nobody.

    ``multi`` finds every person (``detect.group.detect_group`` with its default thresholds);
    otherwise only the most prominent one is returned.
    """
    H, W = image_rgb.shape[:2]
    if multi:
        from . import group

        if group.available():
            people = group.detect_group(image_rgb).people
            people.sort(key=lambda p: -(p.box[2] - p.box[0]) * (p.box[3] - p.box[1]))
            return people
        log.warning("ai-edge-litert unavailable; people who touch may be found as one "
                    "(pip install ai-edge-litert==2.3.0)")
    try:
        mp = _mp()
    except ImportError as exc:  # pragma: no cover - depends on the install
        log.warning("mediapipe unavailable (%s); falling back to OpenCV HOG boxes", exc)
        people = _hog_people(image_rgb)
        return people if multi else people[:1]

    with _quiet_native_stderr():
        if multi:
            return _detect_mp(mp, image_rgb, multi)
        return _detect_reduced(mp, image_rgb)


DETECT_MAX_SIDE = 1536
"""The single-person detector sees a photo larger than this (longest side, pixels) area-averaged
to it: Pose reads a 256² region of interest and a 256² segmentation whatever the photo's size,
and a 3024 x 4032 phone photo cost 0.4-0.8 s at full resolution (its matte upsampled to 12 MP,
the connected components over it). Boxes and landmarks come back in the photo's pixels."""


def _detect_reduced(mp, image_rgb: np.ndarray) -> list[Person]:
    """:func:`_detect_mp` (one person) on the photo reduced to ``DETECT_MAX_SIDE``: -> people in
    the photo's pixel coordinates, masks at the reduced resolution."""
    import cv2

    H, W = image_rgb.shape[:2]
    k = DETECT_MAX_SIDE / max(H, W)
    if k >= 1.0:
        return _detect_mp(mp, image_rgb, False)
    small = cv2.resize(image_rgb, (max(1, round(W * k)), max(1, round(H * k))), interpolation=cv2.INTER_AREA)
    sx, sy = W / small.shape[1], H / small.shape[0]  # edge to edge, as cv2.resize maps them
    people = []
    for p in _detect_mp(mp, small, False):
        x0, y0, x1, y1 = p.box
        lm = None
        if p.landmarks is not None:
            lm = p.landmarks.copy()
            lm[:, 0] *= sx
            lm[:, 1] *= sy
            lm[:, 2] *= sx  # Pose's z is in the units of x
        people.append(Person(box=(x0 * sx, y0 * sy, min(float(W), x1 * sx), min(float(H), y1 * sy)),
                             score=p.score, mask=p.mask, landmarks=lm, method=p.method, extra=p.extra))
    return people


def _detect_mp(mp, image_rgb: np.ndarray, multi: bool) -> list[Person]:
    H, W = image_rgb.shape[:2]
    with pose_graph(mp) as pose:
        if not multi:
            lm, mask = _pose(image_rgb, pose)
            lm, mask = _pose_brightened(image_rgb, pose, lm, mask)
            if lm is None:
                return []
            p = _person_from_pose(lm, mask, H, W)
            return [] if p is None else [p]

        with mp.solutions.selfie_segmentation.SelfieSegmentation(model_selection=0) as seg:
            soft = np.asarray(seg.process(np.ascontiguousarray(image_rgb)).segmentation_mask, np.float32)
        import cv2

        n, labels, stats, _ = cv2.connectedComponentsWithStats((soft > 0.5).astype(np.uint8), connectivity=8)
        min_area = max(256, H * W // 400)
        people: list[Person] = []
        for k in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1 if n > 1 else []:
            if stats[k, cv2.CC_STAT_AREA] < min_area:
                break
            x, y, w, h = (int(v) for v in stats[k, :4])
            pad = int(0.15 * max(w, h))
            xa, ya, xb, yb = max(0, x - pad), max(0, y - pad), min(W, x + w + pad), min(H, y + h + pad)
            # Pose sees only this region, with the other components greyed out so it locks on
            # the right person.
            sub = image_rgb[ya:yb, xa:xb].copy()
            other = (labels[ya:yb, xa:xb] != k) & (labels[ya:yb, xa:xb] != 0)
            sub[other] = 127
            lm, m = _pose(sub, pose)
            comp_mask = np.where(labels == k, soft, 0.0).astype(np.float32)
            if lm is None:
                # Segmentation says "person" but Pose disagrees: keep it only if it is tall.
                if h < 1.5 * w:
                    continue
                people.append(Person(box=(float(x), float(y), float(x + w), float(y + h)), score=0.3,
                                     mask=comp_mask, method="mediapipe-selfie"))
                continue
            lm[:, 0] += xa
            lm[:, 1] += ya
            full = np.zeros((H, W), np.float32)
            if m is not None:
                full[ya:yb, xa:xb] = m
                full = np.maximum(full, comp_mask) * (labels == k)
            else:
                full = comp_mask
            p = _person_from_pose(lm, full, H, W)
            if p is not None:
                people.append(p)
        if not people:
            lm, mask = _pose(image_rgb, pose)
            p = None if lm is None else _person_from_pose(lm, mask, H, W)
            people = [] if p is None else [p]
    return people
