"""The person's silhouette as a bound on the SDF: no surface where the photo shows background.

The network sees the person matted on white (``ModelConfig.input_matte``), so outside the
matte its input holds nothing of the person; yet the surface can reach past it, where the
fitted body sticks out of the outline by more than f may carve (``body_carve``) or the field
overshoots by a pixel at the edge. Evaluating ``max(sdf(x), h(x))`` instead (smoothly:
:func:`smooth_max`, ``MeshConfig.silhouette_blend``), with ``h`` the
distance from x to the silhouette's cone (positive outside it), keeps everything outside the
cone out and leaves the surface inside it untouched: the visual-hull constraint of PIFu-style
methods, from the same matte the network already sees.

``h(x) = (D(π(x)) - margin) · (2 / S) · z / FOCAL``: D is the signed Euclidean distance
transform of the matte (pixels of its S x S side, positive outside, measured from the pixel
edges), π the camera projection, and the factor turns pixels at depth z into metres across the
ray; it is the lateral distance to the cone, within a few per cent of the 3D distance (1-Lipschitz
as the octree's bounds need). Pixels outside the original photo (the padding of a crop framed
like the training renders, where a portrait's legs would be) are not background: the matte
counts as 1 there, so nothing the photo does not show is cut.
"""
from __future__ import annotations

import numpy as np

from .. import camera
from ..errors import ConfigError

MARGIN = 0.002
"""Default margin, a share of the matte's side (1 pixel of a 512 crop): the surface may cross the
matte's 0.5-contour by this much before it is cut."""


SMOOTH = 1.5 / 548
"""Gaussian blur of the cone's signed distance, a share of the matte's side (1.5 pixels of the
example photo's 548-pixel crop)."""


class SilhouetteBound:
    """h(x) for a matte (S, S) in [0, 1] (or bool) in the crop's frame: call with points (N, 3)
    -> (N,) float32 metres, positive outside the silhouette's cone. ``margin``: share of S."""

    def __init__(self, matte: np.ndarray, margin: float = MARGIN, threshold: float = 0.5,
                 smooth: float = SMOOTH) -> None:
        import cv2

        m = np.asarray(matte)
        if m.ndim != 2 or m.shape[0] != m.shape[1] or m.shape[0] < 8 or m.shape[0] > 4096:
            raise ConfigError(f"the silhouette matte must be a square (S, S) image, got {m.shape}")
        if not 0.0 <= margin < 0.5:
            raise ConfigError(f"silhouette margin {margin} must be a share of the side in [0, 0.5)")
        soft = m.astype(np.float32)
        # twice the matte's resolution (its soft edge, bilinearly), so the contour is placed to half
        # a pixel; the signed distance is then blurred: a binary mask's distance transform steps
        # from pixel to pixel, and the cut surface would show every step as a ridge
        self.size = 2 * int(m.shape[0])
        up = cv2.resize(soft, (self.size, self.size), interpolation=cv2.INTER_LINEAR)
        inside = up >= threshold
        self.margin_px = float(margin) * self.size
        self.empty = not inside.any()
        # distances between pixel centres, minus half a pixel: from the pixel edges
        out = cv2.distanceTransform((~inside).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        ins = cv2.distanceTransform(inside.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        signed = np.where(inside, -(ins - 0.5), out - 0.5).astype(np.float32)  # (2S, 2S) pixels
        # still 1-Lipschitz; sigma in pixels of the doubled matte
        self.signed = cv2.GaussianBlur(signed, (0, 0), 2.0 * smooth * m.shape[0]) if smooth > 0 else signed

    def __call__(self, points: np.ndarray) -> np.ndarray:
        import cv2

        p = np.asarray(points, np.float32).reshape(-1, 3)
        z = np.maximum(p[:, 2], 1e-3)
        uv = camera.project_np(p)
        if len(p) == 0:
            return np.zeros(0, np.float32)
        # NDC (+-1 at the outer pixel edges) -> pixel coordinates of the centres' grid
        xy = ((uv + 1.0) * 0.5 * self.size - 0.5).astype(np.float32)  # (N, 2)
        n, cols = len(xy), 4096  # remap's maps must stay below 32767 columns
        rows = -(-n // cols)
        xy = np.concatenate([xy, np.zeros((rows * cols - n, 2), np.float32)]).reshape(rows, cols, 2)
        d = cv2.remap(self.signed, xy[..., 0], xy[..., 1], cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE).reshape(-1)[:n]
        # beyond the crop's edge the distance keeps growing (the edge value is repeated)
        over = np.maximum(np.abs(uv) - 1.0, 0.0).max(1) * (0.5 * self.size)
        px = d + over - self.margin_px
        return (px * (2.0 / self.size) * z / camera.FOCAL).astype(np.float32)

    def normals(self, points: np.ndarray, eps: float = 1e-3) -> np.ndarray:
        """Unit gradient of h at points (N, 3) -> (N, 3) float32 (central differences)."""
        p = np.asarray(points, np.float32).reshape(-1, 3)
        g = np.zeros_like(p)
        for a in range(3):
            e = np.zeros(3, np.float32)
            e[a] = eps
            g[:, a] = (self(p + e) - self(p - e)) / (2 * eps)
        return (g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-8)).astype(np.float32)


def smooth_max(a: np.ndarray, b: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Polynomial smooth maximum of two fields (Quilez's smooth minimum, mirrored): -> (value,
    weight of ``a`` in its gradient). max(a, b) <= value <= max(a, b) + k / 4; where a and b differ
    by more than k it is max(a, b) exactly. Two surfaces that nearly coincide (the field's and the
    cone's, along the outline) then meet smoothly instead of alternating voxel by voxel."""
    if k <= 0:
        return np.maximum(a, b), (a >= b).astype(np.float32)
    h = np.clip(0.5 + (a - b) / (2.0 * k), 0.0, 1.0)
    return (h * a + (1.0 - h) * b + k * h * (1.0 - h)).astype(np.float32), h.astype(np.float32)


def carved_field(d: np.ndarray, h: np.ndarray, blend: float, inflate: float = 0.0, band: float = 0.02) -> np.ndarray:
    """The SDF the meshing evaluates where the person's matte is known: the field d (N,) and the
    cone's distance h (N,) (:class:`SilhouetteBound`) -> (N,) float32.

    ``inflate`` (m) first lowers d by up to that much where a point projects onto the matte's rim:
    by all of it at the outline and outside it, fading linearly to nothing ``band`` (m) inside it.
    A field read from a low-resolution input lies a few millimetres inside the outline of thin,
    convex parts (limbs, the head); lowered along the rim's rays only, the surface reaches out
    across the ray to the outline, and the cone (a smooth maximum, ``blend``) then cuts it there.
    Points deeper than ``band`` inside the outline, the middle of the front and back, keep d. The
    change is at most ``inflate`` and (inflate / band)-Lipschitz: keep that ratio at most 0.5 for
    the octree's bounds (``MeshConfig.band``). Without the cut (inflated about the outline, a tent
    fading outside it as inside) it was worse on the test split: the outline grew outward too."""
    if inflate > 0.0:
        d = d - inflate * np.clip(1.0 + h / band, 0.0, 1.0)
    return smooth_max(d, h, blend)[0]


def photo_matte(mask: np.ndarray, transform: dict | None, image_shape: tuple[int, ...] | None) -> np.ndarray:
    """The detector's matte (S, S) in the crop with the crop's padding (outside the original
    photo, ``transform`` as :func:`phorhum_cli.detect.crop.warp_window` gives it) set to 1."""
    m = np.clip(np.asarray(mask, np.float32), 0.0, 1.0)
    if transform is None or image_shape is None:
        return m
    S = m.shape[0]
    k = float(transform.get("size", S)) / S  # the transform's crop side -> this matte's
    jj, ii = np.meshgrid(np.arange(S) + 0.5, np.arange(S) + 0.5)
    x = (jj * k - transform["offset"][0]) / transform["scale"]
    y = (ii * k - transform["offset"][1]) / transform["scale"]
    h, w = image_shape[:2]
    outside = (x < 0) | (x > w) | (y < 0) | (y > h)
    return np.where(outside, 1.0, m).astype(np.float32)
