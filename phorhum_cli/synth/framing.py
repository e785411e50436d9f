"""How a person is framed in the image, shared by synth and by the photo cropper.

Definition: the *person box* is the tight bounding box of the person's silhouette (the alpha
mask, or equivalently the projection of all visible surface points). Framing is
``height_fraction`` = person-box height / image height and ``centre`` = the person box's centre
in NDC (u, v in [-1, 1], see ``phorhum_cli.camera``). Synth places bodies, at metric size,
so that height_fraction ~ SUBJECT_HEIGHT_FRACTION (+- jitter, and within the distance range)
and centre ~ (0, 0) (+- jitter); a photo crop should do the same: a square crop whose height
is person-box height / SUBJECT_HEIGHT_FRACTION, centred on the person box.
"""
from __future__ import annotations

import numpy as np

from phorhum_cli import camera


def framing_of_points(points: np.ndarray) -> tuple[float, np.ndarray]:
    """Return (height_fraction, centre (2,) NDC) of camera-frame points (N, 3)."""
    uv = camera.project_np(points)
    lo, hi = uv.min(0), uv.max(0)
    return float((hi[1] - lo[1]) / 2.0), (lo + hi) / 2.0


def framing_of_mask(mask: np.ndarray) -> tuple[float, np.ndarray]:
    """Return (height_fraction, centre (2,) NDC) of a (H, W) person mask (0 if empty)."""
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    if len(rows) == 0:
        return 0.0, np.zeros(2)
    h, w = mask.shape
    top, bottom = rows[0] / h * 2 - 1, (rows[-1] + 1) / h * 2 - 1
    left, right = cols[0] / w * 2 - 1, (cols[-1] + 1) / w * 2 - 1
    return float((bottom - top) / 2.0), np.array([(left + right) / 2, (top + bottom) / 2])


def distance_for_height(height_m: float, fraction: float) -> float:
    """Return the distance (m) at which a standing person of ``height_m`` spans ``fraction``
    of the image height (thin-object approximation: fraction = FOCAL * height / (2 d))."""
    return camera.FOCAL * height_m / (2.0 * fraction)
