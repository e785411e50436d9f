"""Pictures of a posed avatar: its albedo under a soft key light, from the front and the side,
rendered by ray casting (``render.mesh_render``, no GL needed)."""
from __future__ import annotations

import numpy as np

from .. import camera
from .skin import vertex_normals

VIEWS = {"front": 0.0, "side": 90.0, "back": 180.0}
"""Named views: the avatar turned this many degrees about its vertical axis (side = the
person's left side toward the viewer)."""


def render_view(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, view: str = "front",
                size: int = 384, extent: np.ndarray | None = None, uv: np.ndarray | None = None,
                texture: np.ndarray | None = None) -> np.ndarray:
    """(size, size, 3) uint8 picture of a Y-up mesh (V, 3) with albedo (V, 3), white background.

    With ``uv`` (V, 2) (v up) and ``texture`` (H, W, 3) float in [0, 1] the albedo is looked up
    in the texture per pixel instead (a decimated textured mesh's vertex colours smear a hem or
    a seam across its large triangles). The mesh is turned about the vertical axis through its
    centre for ``view`` and framed to fit its box, or a box of ``extent`` (3,) about its centre
    (one scale across a strip)."""
    from ..render.mesh_render import render_mesh

    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
    v = np.asarray(vertices, np.float64)
    c = 0.5 * (v.min(0) + v.max(0))
    ext = v.max(0) - v.min(0) if extent is None else np.asarray(extent, np.float64)
    lo, hi = c - 0.5 * ext, c + 0.5 * ext
    a = np.radians(VIEWS[view])
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    p = (v - c) @ Ry.T
    half = 0.5 * max(hi[1] - lo[1], np.linalg.norm([hi[0] - lo[0], hi[2] - lo[2]])) * 1.06
    dist = camera.FOCAL * half + 0.5 * np.linalg.norm([hi[0] - lo[0], hi[2] - lo[2]])
    cam = p * np.array([1.0, -1.0, -1.0]) + np.array([0.0, 0.0, dist])  # Y-up -> camera frame
    n = vertex_normals(cam, faces)
    light = np.array([-0.35, -0.45, -1.0])
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.6 * np.clip(n @ light, 0, 1)  # facing the camera: n . light > 0
    if texture is not None and uv is not None:
        vals, mask = render_mesh(cam, faces, np.concatenate([uv, shade[:, None]], 1), size, size)
        tex = np.asarray(texture, np.float32)
        H, W = tex.shape[:2]
        x = np.clip(np.round(vals[..., 0] * W - 0.5), 0, W - 1).astype(int)
        y = np.clip(np.round((1.0 - vals[..., 1]) * H - 0.5), 0, H - 1).astype(int)
        img = np.clip(tex[y, x] * vals[..., 2:3], 0, 1)
    else:
        img, mask = render_mesh(cam, faces, np.clip(colors * shade[:, None], 0, 1), size, size)
    img[~mask] = 1.0
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def strip(frames: list[np.ndarray], faces: np.ndarray, colors: np.ndarray | None, views=("front", "side"),
          size: int = 320, shared_framing: bool = True, uv: np.ndarray | None = None,
          texture: np.ndarray | None = None) -> np.ndarray:
    """(rows * size, len(frames) * size, 3) uint8: one row per view, one column per frame
    (vertices (V, 3) each, Y-up); ``uv`` / ``texture`` as in :func:`render_view`."""
    ext = np.max([f.max(0) - f.min(0) for f in frames], 0) if shared_framing else None
    rows = [np.concatenate([render_view(f, faces, colors, v, size, ext, uv, texture) for f in frames], 1)
            for v in views]
    return np.concatenate(rows, 0)
