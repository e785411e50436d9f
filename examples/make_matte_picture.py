"""MediaPipe's matte against the refined one (``detect.matte.refine_matte``; README "Evaluation").

Run: .venv/bin/python examples/make_matte_picture.py OUT.png PHOTO...
One row per photo, cropped to the person: the photo, the person cut out onto white with
MediaPipe's matte as it comes, and with the refined matte (what ``reconstruct`` and ``detect
--matte`` use since 2026-12-21). A photo with a ``<stem>_mask.png`` beside it gets a fourth
tile, its true mask, and the IoU of both mattes against it is printed.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def row(photo: Path, height: int = 360) -> np.ndarray:
    import cv2

    from phorhum_cli.detect.matte import refine_matte
    from phorhum_cli.detect.people import detect_people
    from phorhum_cli.io.images import load_image

    img = load_image(photo)
    person = detect_people(img)[0]
    from phorhum_cli.detect.crop import resize_mask

    raw = resize_mask(person.mask, img.shape[:2])  # a large photo's is at detection's reduced side
    ref = refine_matte(img, raw)
    x0, y0, x1, y1 = (int(round(v)) for v in person.box)
    pad = int(0.06 * max(x1 - x0, y1 - y0))
    H, W = raw.shape
    x0, y0, x1, y1 = max(0, x0 - pad), max(0, y0 - pad), min(W, x1 + pad), min(H, y1 + pad)

    def cut(a):
        return (img * a[..., None] + 255.0 * (1 - a[..., None])).astype(np.uint8)

    tiles = [img, cut(raw), cut(ref)]
    true_path = photo.with_name(f"{photo.stem}_mask.png")
    if true_path.exists():
        true = load_image(true_path)[..., 0] > 127
        for name, m in (("MediaPipe", raw), ("refined", ref)):
            iou = ((m > 0.5) & true).sum() / ((m > 0.5) | true).sum()
            print(f"{photo.name}: {name} matte IoU {iou:.4f} against the true mask")
        tiles.append(np.repeat((true * 255).astype(np.uint8)[..., None], 3, -1))
    s = height / (y1 - y0)
    size = (max(1, round((x1 - x0) * s)), height)
    return np.concatenate([cv2.resize(t[y0:y1, x0:x1], size, interpolation=cv2.INTER_AREA) for t in tiles], 1)


def main() -> None:
    from phorhum_cli.io.images import save_png

    out, photos = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
    rows = [row(p) for p in photos]
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    save_png(out, np.concatenate(rows, 0))
    print(out)


if __name__ == "__main__":
    main()
