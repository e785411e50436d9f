"""Contact sheet of a synthetic dataset: one row per example, columns shaded image,
front albedo, back albedo, normals, mask."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .dataset import load_example


def contact_sheet(files: list[Path], tile: int = 192) -> np.ndarray:
    """Return an RGB uint8 contact sheet (rows = examples) of example files."""
    import cv2

    rows = []
    for f in files:
        ex = load_example(f)
        n = ex["normal_front"].astype(np.float32)
        nimg = np.where(ex["mask"][..., None] > 0, (n * 0.5 + 0.5) * 255, 0).astype(np.uint8)
        cells = [ex["image"], ex["albedo_front"], ex["albedo_back"], nimg, np.repeat(ex["mask"][..., None] * 255, 3, 2)]
        rows.append(np.concatenate([cv2.resize(c, (tile, tile), interpolation=cv2.INTER_AREA) for c in cells], 1))
    return np.concatenate(rows, 0)


def write_preview(out: Path, count: int = 8) -> Path:
    """Write DIR/preview.png from the first ``count`` examples; return its path."""
    import cv2

    files = sorted(Path(out).glob("shard-*/ex-*.npz"))[:count]
    sheet = contact_sheet(files)
    path = Path(out) / "preview.png"
    cv2.imwrite(str(path), sheet[..., ::-1])
    return path
