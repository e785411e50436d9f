"""README picture of a group photo reconstructed with `--all` and put back with `composite`.

    python examples/make_group_pictures.py [--out examples/pictures] [--resolution 128]

The group photo is the real photo examples/pifu_ryota.png pasted three times onto
examples/opencv_building.jpg, each copy as tall as a person of the same height would look at its
feet's distance below the horizon of a level camera (the middle row), so the three stand at
different depths on one lawn. Writes ``group_photo.png`` (the photo, kept for re-runs) and
``group_roundtrip.png``: the photo | boxes and masks from `detect --all` | the reconstructed
people composited back into the same photo from group.json | the same group in another scene.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FEET = [(150, 585), (520, 530), (370, 505)]
"""(left x, feet row) of each pasted person in the 868 x 600 scene."""


def group_photo() -> np.ndarray:
    import cv2

    from phorhum_cli.io.images import load_image

    scene = load_image(ROOT / "examples" / "opencv_building.jpg").copy()
    img = load_image(ROOT / "examples" / "pifu_ryota.png")
    mask = load_image(ROOT / "examples" / "pifu_ryota_mask.png")[..., 0] > 127
    ys, xs = np.nonzero(mask)
    cut = img[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    cm = mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    horizon = (scene.shape[0] - 1) / 2
    for k, (x, feet) in sorted(enumerate(FEET), key=lambda e: e[1][1]):  # far ones first
        h = int(round(0.95 * (feet - horizon)))
        s = h / cut.shape[0]
        c = cv2.resize(cut, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        m = cv2.resize(cm.astype(np.uint8), None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST) > 0
        if k % 2:
            c, m = c[:, ::-1], m[:, ::-1]
        top = feet - m.shape[0]
        region = (slice(top, top + m.shape[0]), slice(x, x + m.shape[1]))
        scene[region][m] = c[m]
    return scene


def main() -> None:
    import cv2

    from phorhum_cli.composite import make_group_picture
    from phorhum_cli.detect.group import detect_group
    from phorhum_cli.io.images import load_image, save_png
    from phorhum_cli.pipeline import reconstruct_group

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=ROOT / "examples" / "pictures")
    ap.add_argument("--resolution", type=int, default=128)
    args = ap.parse_args()
    photo = group_photo()
    save_png(args.out / "group_photo.png", photo)
    work = Path(tempfile.mkdtemp(prefix="phorhum-group-"))
    try:
        people = detect_group(photo).people
        over = photo.astype(np.float32).copy()
        colours = [(230, 80, 60), (60, 160, 230), (240, 200, 40), (120, 220, 120)]
        for i, p in enumerate(sorted(people, key=lambda p: p.box[0])):
            col = colours[i % len(colours)]
            m = p.mask > 0.5
            over[m] = 0.5 * over[m] + 0.5 * np.array(col, np.float32)
        over = over.astype(np.uint8)
        for i, p in enumerate(sorted(people, key=lambda p: p.box[0])):
            col = colours[i % len(colours)]
            x0, y0, x1, y1 = (int(round(v)) for v in p.box)
            cv2.rectangle(over, (x0, y0), (x1, y1), col, 2)
            cv2.putText(over, str(i), (x0 + 4, y0 + 22), cv2.FONT_HERSHEY_SIMPLEX, 0.8, col, 2)
        rec = reconstruct_group(args.out / "group_photo.png", work, resolution=args.resolution, device="cpu")
        back = make_group_picture(args.out / "group_photo.png", [rec["out_dir"]], work / "back.png", device="cpu")
        other = make_group_picture(ROOT / "examples" / "skimage_rocket.jpg", [rec["out_dir"]], work / "other.png",
                                   device="cpu")
        H = photo.shape[0]
        panels = [photo, over, load_image(back["image"]), load_image(other["image"])]
        panels = [cv2.resize(p, (int(round(p.shape[1] * H / p.shape[0])), H)) for p in panels]
        save_png(args.out / "group_roundtrip.png", np.concatenate(panels, 1))
        for p in rec["people"]:
            pl = p["placement"]
            print(f"person {p['index']}: feet at x {pl['feet'][0]:+.2f} m, depth {pl['feet'][2]:.2f} m, "
                  f"height {pl['height_m']:.2f} m, yaw {pl['yaw_deg']:+.1f} deg ({pl['source']})")
        print(f"ground {rec['ground_m']:.2f} m below the camera; wrote {args.out / 'group_roundtrip.png'}")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
