"""Group-photo detection (`phorhum detect --all`): seconds for a 1920 x 1080 photo with N people.

    python benchmarks/detect.py [--runs 3] [--picture examples/pictures/group_detect.png]

The photos are the test suite's composites (tests/detect/test_group.py): the real photo
examples/pifu_ryota.png scaled to 620-720 px tall, mirrored every other time, and pasted side by
side overlapping by 15-40 % of a person's width, so recall and mask IoU are measured against true
masks. Prints a Markdown table (README "Group photos"): median seconds of ``--runs`` runs, the
goal (1 s + 0.5 s per person), people found and the worst mask IoU. ``--picture`` also draws
the 6-person photo with boxes, masks and landmarks.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "detect"))

COLOURS = [(230, 60, 60), (60, 200, 80), (60, 110, 240), (240, 200, 40), (210, 70, 220), (40, 210, 220)]


def draw(img: np.ndarray, people) -> np.ndarray:
    """The photo with each person's mask tinted, box drawn and body landmarks dotted."""
    import cv2

    out = img.astype(np.float32)
    for k, p in enumerate(people):
        c = np.array(COLOURS[k % len(COLOURS)], np.float32)
        a = 0.45 * np.clip(p.mask, 0, 1)[..., None]
        out = out * (1 - a) + c * a
    out = out.astype(np.uint8)
    for k, p in enumerate(people):
        c = COLOURS[k % len(COLOURS)]
        x0, y0, x1, y1 = (int(round(v)) for v in p.box)
        cv2.rectangle(out, (x0, y0), (x1, y1), c, 3)
        cv2.putText(out, f"person{k}", (x0 + 4, y0 - 10), cv2.FONT_HERSHEY_SIMPLEX, 1.0, c, 2, cv2.LINE_AA)
        for x, y, _, v in p.landmarks[11:29]:
            if v > 0.5:
                cv2.circle(out, (int(x), int(y)), 5, (255, 255, 255), -1)
                cv2.circle(out, (int(x), int(y)), 5, c, 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--picture", type=Path, default=None)
    args = ap.parse_args()

    from test_group import compose_group  # the same composites the tests check

    from phorhum_cli.detect.group import detect_group

    heights = [700, 660, 720, 680, 640, 700]
    print("| people | detect s (median) | goal s | found | worst mask IoU |")
    print("|---|---|---|---|---|")
    for n in (1, 2, 4, 6):
        img, visible, _ = compose_group(1920, 1080, heights[:n], [0, 0.3, 0.4, 0.15, 0.35, 0.25][:n], seed=n)
        detect_group(img)  # load the models once
        times = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            res = detect_group(img)
            times.append(time.perf_counter() - t0)
        ious = [max(((p.mask > 0.5) & t).sum() / ((p.mask > 0.5) | t).sum() for p in res.people)
                if res.people else 0.0 for t in visible]
        print(f"| {n} | {statistics.median(times):.2f} | {1 + 0.5 * n:.1f} | {len(res.people)} / {n} | "
              f"{min(ious):.2f} |")
        if args.picture and n == 6:
            import cv2

            from phorhum_cli.io.images import save_png

            pic = draw(img, res.people)
            save_png(args.picture, cv2.resize(pic, (960, 540), interpolation=cv2.INTER_AREA))


if __name__ == "__main__":
    main()
