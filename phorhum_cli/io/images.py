"""Image loading and saving with the validation a user's file needs."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import InputImageError, OutputError
from .atomic import mkstemp

MAX_PIXELS = 100_000_000
"""Larger images are refused before decoding (decompression-bomb guard)."""
MIN_SIDE = 16


def load_image(path: str | Path) -> np.ndarray:
    """Load a JPEG/PNG (any mode, 8/16 bit, EXIF orientation applied) as (H, W, 3) uint8 RGB.

    RGBA is composited over white; grayscale is expanded; 16-bit is scaled to 8-bit.
    """
    from PIL import Image, ImageOps

    path = Path(path)
    if not path.exists():
        raise InputImageError(f"{path}: no such file; check the path")
    if path.is_dir():
        raise InputImageError(f"{path} is a directory; pass an image file (JPEG or PNG)")
    if path.stat().st_size == 0:
        raise InputImageError(f"{path} is empty (0 bytes); pass a JPEG or PNG image")
    Image.MAX_IMAGE_PIXELS = MAX_PIXELS
    try:
        with Image.open(path) as im:
            w, h = im.size
            if w * h > MAX_PIXELS:
                raise InputImageError(f"{path} is {w}x{h} pixels, over the {MAX_PIXELS // 1_000_000} MP limit; downscale it first")
            if min(w, h) < MIN_SIDE:
                raise InputImageError(f"{path} is only {w}x{h} pixels; phorhum needs at least {MIN_SIDE}x{MIN_SIDE}")
            im.load()
            im = ImageOps.exif_transpose(im)
            arr = _to_rgb8(im)
    except InputImageError:
        raise
    except Image.DecompressionBombError:
        raise InputImageError(f"{path} declares an absurd size (decompression bomb guard); downscale it first") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputImageError(f"{path} is not a readable image ({exc.__class__.__name__}: {exc}); "
                              "pass a complete JPEG or PNG file") from None
    return arr


def _to_rgb8(im) -> np.ndarray:
    from PIL import Image

    if im.mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(im, dtype=np.float64)
        a = np.clip(a / (65535.0 if a.max() > 255 else 255.0) * 255.0, 0, 255).astype(np.uint8)
        return np.repeat(a[..., None], 3, axis=-1)
    if im.mode in ("RGBA", "LA", "PA") or (im.mode == "P" and "transparency" in im.info):
        im = im.convert("RGBA")
        bg = Image.new("RGBA", im.size, (255, 255, 255, 255))
        im = Image.alpha_composite(bg, im)
    return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def square_resize(image: np.ndarray, size: int) -> np.ndarray:
    """Pad (white, centred) to a square and resize to (size, size, 3) uint8 with area filtering."""
    import cv2

    h, w = image.shape[:2]
    s = max(h, w)
    canvas = np.full((s, s, 3), 255, np.uint8)
    y0, x0 = (s - h) // 2, (s - w) // 2
    canvas[y0:y0 + h, x0:x0 + w] = image
    interp = cv2.INTER_AREA if s > size else cv2.INTER_LINEAR
    return cv2.resize(canvas, (size, size), interpolation=interp)


def refuse_existing(paths, hint: str = "pass --overwrite or choose another -o") -> None:
    """OutputError naming the first of ``paths`` that exists (nothing is replaced unasked)."""
    there = [Path(p) for p in paths if Path(p).exists()]
    if there:
        raise OutputError(f"{there[0]} already exists; {hint}")


_CREATED_DIRS: list[Path] = []
"""Folders :func:`check_writable_dir` created in this process, outermost first, so that a command
that fails afterwards leaves none of them behind empty (:func:`remove_created_dirs`)."""


def check_writable_dir(path: str | Path) -> Path:
    """Create ``path`` if needed and check it can be written; raise OutputError otherwise.
    Folders it creates are remembered for :func:`remove_created_dirs`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"output {path} exists and is not a directory; choose another --out")
    missing = [p for p in [path, *path.parents] if not p.exists()][::-1]  # outermost first
    try:
        path.mkdir(parents=True, exist_ok=True)
        _CREATED_DIRS.extend(p.absolute() for p in missing)
        fd, probe = tempfile.mkstemp(prefix=".phorhum-probe-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write to output directory {path} ({exc.strerror}); choose another --out") from None
    return path


def forget_created_dirs() -> None:
    """Start a new command: the folders created before it are no longer its to remove."""
    _CREATED_DIRS.clear()


def remove_created_dirs() -> None:
    """Remove the folders :func:`check_writable_dir` created that are still empty, innermost
    first: a command that failed leaves no empty output folder behind (one a user already had
    is never touched)."""
    while _CREATED_DIRS:
        p = _CREATED_DIRS.pop()
        try:
            p.rmdir()  # only an empty folder goes
        except OSError:
            pass


def save_png(path: str | Path, image: np.ndarray) -> None:
    """Save (H, W, 3|4) uint8 or float [0, 1] as PNG, atomically (temp name + rename)."""
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    path = Path(path)
    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        Image.fromarray(arr).save(tmp, format="PNG")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
