"""Square crops that frame a person the way phorhum's training images do.

Training framing (``phorhum_cli.camera``): a standing person about SUBJECT_DISTANCE metres away
fills SUBJECT_HEIGHT_FRACTION of the image height, centred. So the crop's side is
``full_height / SUBJECT_HEIGHT_FRACTION`` and the box centre goes to the crop centre.

When only part of the body is visible (upper-body shots) the full-body height is estimated from
the landmarks (head-to-shoulder, shoulder-to-hip lengths) and the crop is anchored at the top of
the head, so the person has the size and place they would have in a full-body training picture;
the missing lower part falls outside the photo and is padded.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import camera
from ..errors import ConfigError, NoPersonError
from . import people as P
from .matte import MatteConfig, refine_matte

log = logging.getLogger(__name__)

# Vertical body proportions (fraction of stature measured from the top of the head), adult
# averages from anthropometric tables; good to ~5 %.
_SHOULDER = 0.18
"""Acromion (shoulder joint landmark) below the top of the head."""
_HIP = 0.48
"""Hip joint landmark below the top of the head."""
_KNEE = 0.72
_ANKLE = 0.96


@dataclass
class CropResult:
    """A square crop of one person and how it maps to the original photo."""

    crop: np.ndarray
    """(S, S, 3) uint8 RGB crop, framed like the training data."""
    box: tuple[float, float, float, float]
    """(x0, y0, x1, y1) of the visible person in the original photo, pixels."""
    transform: dict
    """Original pixel (x, y) -> crop pixel ``(x * scale + offset[0], y * scale + offset[1])``;
    keys ``scale``, ``offset``, ``window`` (x0, y0, side in the original), ``size`` (S)."""
    mask: np.ndarray | None = None
    """(S, S) float32 silhouette in the crop, or None (HOG fallback)."""
    full_height: float = 0.0
    """Estimated standing height of the person in original pixels (= box height if full body)."""
    partial: bool = False
    """True when the feet are not in the photo and the height was estimated from landmarks."""
    method: str = ""
    """Detector that found the person."""
    extra: dict = field(default_factory=dict)
    unmatted: np.ndarray | None = None
    """(S, S, 3) uint8: with ``matte``, the same crop before its background was whitened (padded
    as ``pad`` says); None otherwise."""

    def landmark_crop(self) -> np.ndarray:
        """The crop the body fit finds MediaPipe's landmarks on: the unmatted one for a person
        whose full height is in the photo, the matted one for a partial person. On 120 generated
        full-height people (``benchmarks/fit.py --matte detector``) the whitened background cost
        the side views 20 mm PA-MPJPE (63 against 44 mm; up to 263 mm where the matte stopped at
        a dress's hem or white trousers vanished into the white); in a portrait, which fills a
        small part of its crop, the photo's own background misled MediaPipe (Grace Hopper's hips in
        her chest), and the matte is what keeps the landmarks on the person."""
        if self.unmatted is None or self.partial:
            return self.crop
        return self.unmatted

    def to_json(self) -> dict:
        """Everything but the pixels, JSON-ready."""
        return {"format": "phorhum-crop/1", "box": [round(float(v), 2) for v in self.box],
                "transform": self.transform, "full_height": round(float(self.full_height), 2),
                "partial": self.partial, "method": self.method,
                "height_fraction": camera.SUBJECT_HEIGHT_FRACTION, **self.extra}


def estimate_full_height(person: P.Person, image_height: int) -> tuple[float, bool]:
    """Return (standing height in pixels, partial?) for a detected person.

    Full body in view (ankles visible and the box not cut by the bottom edge): the box height.
    Otherwise the stature is extrapolated from the highest-confidence landmark pair.
    """
    x0, y0, x1, y1 = person.box
    box_h = y1 - y0
    lm = person.landmarks
    cut = y1 >= image_height - 2
    if lm is None:
        return box_h, cut
    vis = lm[:, 3] > P.VISIBLE
    inside = (lm[:, 1] >= 0) & (lm[:, 1] < image_height - 1)
    seen = vis & inside
    if seen[[P.L_ANKLE, P.R_ANKLE]].any() and not cut:
        return box_h, False

    def mean_y(idx):
        ok = [i for i in idx if seen[i]]
        return None if not ok else float(np.mean(lm[ok, 1]))

    top = y0  # the box top is the top of the head for anyone shot upright
    for idx, frac in (([P.L_KNEE, P.R_KNEE], _KNEE), ([P.L_HIP, P.R_HIP], _HIP),
                      ([P.L_SHOULDER, P.R_SHOULDER], _SHOULDER)):
        y = mean_y(idx)
        if y is not None and y - top > 0.05 * box_h:
            return max(box_h, (y - top) / frac), True
    return box_h, cut


def crop_window(box: tuple[float, float, float, float], full_height: float,
                height_fraction: float = camera.SUBJECT_HEIGHT_FRACTION,
                partial: bool = False) -> tuple[float, float, float]:
    """Return the square crop window (x0, y0, side) in original pixels for a person's box.

    Full body: the box centre goes to the window centre and the height to ``height_fraction``
    of the side. Partial: same size, anchored so the head top sits where a full body's would.
    """
    if not 0.05 < height_fraction <= 1.0:
        raise ConfigError(f"height fraction {height_fraction} must be in (0.05, 1]; use a margin below 0.475")
    bx0, by0, bx1, by1 = box
    side = max(full_height, 1.0) / height_fraction
    # A lying or very wide person: make sure the whole box still fits.
    side = max(side, (bx1 - bx0) / height_fraction)
    cx = 0.5 * (bx0 + bx1)
    if partial:
        top = by0 - 0.5 * (1.0 - height_fraction) * side
    else:
        top = 0.5 * (by0 + by1) - 0.5 * side
    return cx - 0.5 * side, top, side


def background_colour(image_rgb: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    """Median colour of the photo's border pixels that are not the person: (3,) uint8."""
    H, W = image_rgb.shape[:2]
    border = np.zeros((H, W), bool)
    b = max(1, min(H, W) // 50)
    border[:b], border[-b:], border[:, :b], border[:, -b:] = True, True, True, True
    if mask is not None:
        border &= mask < 0.5
    if border.sum() < 16:
        return np.array([255, 255, 255], np.uint8)
    return np.median(image_rgb[border], axis=0).astype(np.uint8)


def warp_window(image: np.ndarray, window: tuple[float, float, float], size: int,
                fill, interpolation=None, source_scale: tuple[float, float] = (1.0, 1.0)) -> tuple[np.ndarray, dict]:
    """Resample the square ``window`` of ``image`` to (size, size): -> (crop, transform dict).

    ``source_scale`` (kx, ky): ``image`` is the photo the window was chosen in, resized by these
    factors (``cv2.resize`` to (round(W kx), round(H ky))); the window and the returned transform
    stay in that photo's pixels, so the crop is the same as the full photo's up to the
    resampling."""
    import cv2

    x0, y0, side = window
    s = size / side
    kx, ky = source_scale
    # pixel centres: x in the photo is (x_r + 0.5) / kx - 0.5 in the resized image
    M = np.array([[s / kx, 0.0, s * (0.5 / kx - 0.5 - x0)], [0.0, s / ky, s * (0.5 / ky - 0.5 - y0)]], np.float64)
    step = s / max(min(kx, ky), 1e-12)  # crop pixels per source pixel
    if interpolation is None:
        interpolation = cv2.INTER_AREA if step < 1 else cv2.INTER_LINEAR
    if interpolation == cv2.INTER_AREA:
        # warpAffine has no area filter: pre-blur by the downscale factor instead.
        sigma = 0.5 / step if step < 0.7 else 0
        src = cv2.GaussianBlur(image, (0, 0), sigma) if sigma else image
        interpolation = cv2.INTER_LINEAR
    else:
        src = image
    if fill is None:
        border, value = cv2.BORDER_REPLICATE, 0.0
    elif np.ndim(fill) == 0:
        border, value = cv2.BORDER_CONSTANT, float(fill)
    else:
        border, value = cv2.BORDER_CONSTANT, tuple(float(v) for v in fill)
    out = cv2.warpAffine(src, M, (size, size), flags=interpolation, borderMode=border, borderValue=value)
    tf = {"scale": float(s), "offset": [float(-x0 * s), float(-y0 * s)],
          "window": [float(x0), float(y0), float(side)], "size": int(size)}
    return out, tf


WORK_SCALE = 2.0
"""A photo much larger than its crop is matted and cut out at this many times the crop's
resolution (area-averaged first), not at its own: a 3024 x 4032 phone photo's refined matte,
white background and anti-aliasing blur at full resolution took 1.4 s for a 512² crop."""
WORK_MIN_SIDE = 1024
"""Photos up to this side (longest, pixels) are always cut out at their own resolution."""


def _working_copy(image_rgb: np.ndarray, scale: float) -> tuple[np.ndarray, tuple[float, float]]:
    """The photo area-averaged to ``scale`` times its size, and the (kx, ky) it was resized by;
    the photo itself, (1, 1), where that would not halve it or the photo is at most
    ``WORK_MIN_SIDE`` (the work is cheap there, and the shipped examples keep their crops)."""
    import cv2

    H, W = image_rgb.shape[:2]
    if scale >= 0.5 or max(H, W) <= WORK_MIN_SIDE:
        return image_rgb, (1.0, 1.0)
    w, h = max(16, round(W * scale)), max(16, round(H * scale))
    return cv2.resize(image_rgb, (w, h), interpolation=cv2.INTER_AREA), (w / W, h / H)


def resize_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A person's matte (any resolution of the photo) at ``shape`` (h, w)."""
    import cv2

    m = np.asarray(mask, np.float32)
    if m.shape == tuple(shape):
        return m
    interp = cv2.INTER_AREA if m.shape[0] > shape[0] else cv2.INTER_LINEAR
    return np.clip(cv2.resize(m, (shape[1], shape[0]), interpolation=interp), 0.0, 1.0)


def crop_from_person(image_rgb: np.ndarray, person: P.Person, size: int = 512,
                     margin: float | None = None, matte: bool = False, pad: str = "background",
                     matte_cfg: MatteConfig = MatteConfig(), others: np.ndarray | None = None) -> CropResult:
    """Crop one detected person, framed like training: -> CropResult.

    margin : share of the crop side left above and below a full-height person (default
        (1 - SUBJECT_HEIGHT_FRACTION) / 2, the training framing).
    matte : replace the background with white using the person's mask.
    pad : colour outside the photo: ``background`` (median border colour), ``white`` or ``edge``.
    matte_cfg : how the detector's mask is refined on the photo's edges before it is used
        (:func:`.matte.refine_matte`); the framing keeps the detector's own box.
    others : (h, w) float in [0, 1], any resolution of the photo: the other people of a group
        photo, whitened (where this person's mask does not cover them) in the ``unmatted`` crop
        the body fit reads, so MediaPipe's single-person model cannot take a neighbour's limbs.
    """
    import cv2

    if size < 16:
        raise ConfigError(f"crop size {size} must be at least 16 pixels")
    frac = camera.SUBJECT_HEIGHT_FRACTION if margin is None else 1.0 - 2.0 * margin
    if margin is not None and not 0.0 <= margin < 0.475:
        raise ConfigError(f"--margin {margin} must be in [0, 0.475) (share of the crop side above and below the person)")
    H, W = image_rgb.shape[:2]
    full_h, partial = estimate_full_height(person, H)
    window = crop_window(person.box, full_h, frac, partial)
    # a photo far larger than the crop: matted and cut out from its copy at WORK_SCALE times the
    # crop's resolution (the window and the transform stay in the photo's pixels)
    work, k = _working_copy(image_rgb, WORK_SCALE * size / window[2])
    person_mask = (None if person.mask is None else
                   refine_matte(work, resize_mask(person.mask, work.shape[:2]), matte_cfg))
    if pad == "white":
        fill = (255, 255, 255)
    elif pad == "edge":
        fill = None
    elif pad == "background":
        fill = tuple(int(v) for v in background_colour(work, person_mask))
    else:
        raise ConfigError(f"pad {pad!r} must be one of background, white, edge")

    def cut(src, fill):
        if fill is None:
            return warp_window(src, window, size, None, cv2.INTER_LINEAR, source_scale=k)
        return warp_window(src, window, size, fill, source_scale=k)

    unmatted = None
    if matte and person_mask is not None:
        seen = work
        if others is not None:  # the neighbours whitened where this person does not cover them
            o = np.clip(resize_mask(others, work.shape[:2]) - person_mask, 0.0, 1.0)[..., None]
            seen = (work * (1.0 - o) + 255.0 * o).astype(np.uint8)
        unmatted, _ = cut(seen, fill)
        a = person_mask[..., None]
        crop, tf = cut((work * a + 255.0 * (1 - a)).astype(np.uint8), (255, 255, 255))
    else:
        crop, tf = cut(work, fill)
    mask = None
    if person_mask is not None:
        mask, _ = warp_window(person_mask, window, size, 0.0, cv2.INTER_LINEAR, source_scale=k)
    return CropResult(crop=crop, box=tuple(float(v) for v in person.box), transform=tf, mask=mask,
                      full_height=float(full_h), partial=bool(partial), method=person.method,
                      extra={"score": round(person.score, 3)}, unmatted=unmatted)


def crop_people(image_rgb: np.ndarray, name: str = "image", all_people: bool = False, size: int = 512,
                margin: float | None = None, matte: bool = False, pad: str = "background") -> list[CropResult]:
    """Detect and crop every person (``all_people``) or the most prominent one.

    Raises NoPersonError naming ``name`` when nobody is found.
    """
    img = _check_image(image_rgb, name)
    found = P.detect_people(img, multi=all_people)
    if not found:
        raise NoPersonError(f"{name}: no person found; pass a photo with a clearly visible, "
                            "mostly upright person, or a square crop of one")
    return [crop_from_person(img, p, size=size, margin=margin, matte=matte, pad=pad) for p in found]


def crop_group(image_rgb: np.ndarray, name: str = "image", config=None, size: int = 512,
               margin: float | None = None, matte: bool = False, pad: str = "background"):
    """Detect and crop every person in a group photo, left to right.

    config : ``group.GroupConfig`` thresholds (default: its defaults).
    Returns (crops, skipped): one CropResult per person kept, and ``group.Skipped`` records
    saying why the other detections were dropped. Raises NoPersonError when nobody is kept.
    """
    from . import group as G

    img = _check_image(image_rgb, name)
    config = G.GroupConfig() if config is None else config
    if G.available():
        res = G.detect_group(img, config)
        found, skipped = res.people, res.skipped
    else:  # pragma: no cover - depends on the install
        found = sorted(P.detect_people(img, multi=True), key=lambda p: p.box[0] + p.box[2])
        skipped = []
    if not found:
        why = "; ".join(s.reason for s in skipped[:3])
        hint = (f" ({len(skipped)} skipped: {why}); lower the thresholds" if skipped
                else "; pass a photo with clearly visible, mostly upright people")
        raise NoPersonError(f"{name}: no person found{hint}")
    masks = [p.mask for p in found]
    shape = next((m.shape for m in masks if m is not None), None)
    masks = [None if m is None else resize_mask(m, shape) for m in masks]

    def others(i):  # the union of the other people's masks (whitened in the crop the fit reads)
        rest = [m for j, m in enumerate(masks) if j != i and m is not None]
        return np.maximum.reduce(rest) if rest else None

    crops = [crop_from_person(img, p, size=size, margin=margin, matte=matte, pad=pad, others=others(i))
             for i, p in enumerate(found)]
    return crops, skipped


def crop_person(image_rgb: np.ndarray, name: str = "image", size: int = 512, margin: float | None = None,
                matte: bool = False, pad: str = "background") -> CropResult:
    """Detect the most prominent person and return the training-framed square crop.

    image_rgb : (H, W, 3) uint8 RGB photo.  Raises NoPersonError (naming ``name``) if nobody.
    """
    return crop_people(image_rgb, name=name, all_people=False, size=size, margin=margin,
                       matte=matte, pad=pad)[0]


def _check_image(image_rgb: np.ndarray, name: str) -> np.ndarray:
    from ..errors import InputImageError

    a = np.asarray(image_rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise InputImageError(f"{name}: expected an (H, W, 3) uint8 RGB image, got {a.dtype} {a.shape}")
    if min(a.shape[:2]) < 16:
        raise InputImageError(f"{name}: image is only {a.shape[1]}x{a.shape[0]} pixels; need at least 16x16")
    return np.ascontiguousarray(a)


def crop_files(out_dir: Path, stem: str) -> list[Path]:
    """The files :func:`save_crop` may write for ``stem`` in ``out_dir``."""
    out_dir = Path(out_dir)
    return [out_dir / f"{stem}.png", out_dir / f"{stem}.json", out_dir / f"{stem}_mask.png"]


def save_crop(result: CropResult, out_dir: Path, stem: str) -> dict[str, Path]:
    """Write ``stem.png`` (crop), ``stem.json`` (box + transform) and ``stem_mask.png``."""
    import json
    import os

    from ..io.atomic import mkstemp
    from ..io.images import save_png

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"crop": out_dir / f"{stem}.png", "json": out_dir / f"{stem}.json"}
    save_png(paths["crop"], result.crop)
    if result.mask is not None:
        paths["mask"] = out_dir / f"{stem}_mask.png"
        save_png(paths["mask"], np.repeat(result.mask[..., None], 3, axis=-1))
    meta = result.to_json()
    meta["files"] = {k: v.name for k, v in paths.items()}
    fd, tmp = mkstemp(prefix=f".{stem}.", suffix=".json", dir=out_dir)
    with os.fdopen(fd, "w") as fh:
        json.dump(meta, fh, indent=2)
    os.replace(tmp, paths["json"])
    return paths
