"""Mesh writers (GLB / OBJ / PLY with vertex colours), atomic."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .atomic import mkstemp

FORMATS = ("glb", "obj", "ply")


def to_trimesh(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None):
    """Build a trimesh.Trimesh; colours (V, 3) float [0, 1] or uint8 become RGBA vertex colours."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False)
    if colors is not None:
        c = np.asarray(colors)
        if c.dtype != np.uint8:
            c = (np.clip(c, 0, 1) * 255 + 0.5).astype(np.uint8)
        rgba = np.concatenate([c, np.full((len(c), 1), 255, np.uint8)], axis=1)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, vertex_colors=rgba)
    return mesh


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray,
               colors: np.ndarray | None = None) -> Path:
    """Write a vertex-coloured mesh; the format comes from the suffix (.glb, .obj, .ply)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise ConfigError(f"mesh format {fmt!r} is not supported; use one of {', '.join(FORMATS)}")
    mesh = to_trimesh(vertices, faces, colors)
    data = mesh.export(file_type=fmt)
    if isinstance(data, str):
        data = data.encode()
    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=f".{fmt}", dir=path.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)
    return path


def camera_to_upright(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map camera-frame vertices (x right, y down, z forward) to the Y-up frame of glTF and
    most viewers, standing on y = 0 and centred on x = z = 0.

    Returns (vertices (V, 3) float32, offset (3,)): upright = R @ v + offset with
    R = diag(1, -1, -1), a proper rotation (180 degrees about x), so winding is kept.
    """
    v = np.asarray(vertices, np.float64) * np.array([1.0, -1.0, -1.0])
    if len(v) == 0:
        return v.astype(np.float32), np.zeros(3)
    lo, hi = v.min(0), v.max(0)
    offset = -np.array([(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2])
    return (v + offset).astype(np.float32), offset
