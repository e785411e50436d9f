"""Compose the README banner from reconstruction result folders.

    python examples/make_banner.py OUT.png RESULT_DIR [RESULT_DIR...]

One row per result: the network's input crop, then front/back normals, albedo and shading.
"""
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

COLS = ["input", "front_normals", "back_normals", "front_albedo", "back_albedo", "front_shaded", "back_shaded"]


def row(result: Path, size: int) -> np.ndarray:
    tiles = []
    for c in COLS:
        p = result / ("input.png" if c == "input" else f"preview_{c}.png")
        im = Image.open(p).convert("RGB").resize((size, size), Image.LANCZOS)
        tiles.append(np.asarray(im))
    return np.concatenate(tiles, axis=1)


def main() -> None:
    out, results = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
    size = 192
    rows = [row(r, size) for r in results]
    header = Image.new("RGB", (size * len(COLS), 22), (255, 255, 255))
    d = ImageDraw.Draw(header)
    for i, c in enumerate(COLS):
        d.text((i * size + 6, 5), c.replace("_", " "), fill=(0, 0, 0))
    img = np.concatenate([np.asarray(header)] + rows, axis=0)
    Image.fromarray(img).save(out)


if __name__ == "__main__":
    main()
