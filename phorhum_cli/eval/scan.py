"""A user's 3D scan as a test set: load, normalise to metres standing in the phorhum camera frame,
and render it at several yaws and lights into :class:`~phorhum_cli.eval.runner.Example` s.

Renders use per-vertex values: the lead's first-hit ray caster (``render.mesh_render``) and
Lambertian SH9 shading (``render.sh``) evaluated at the vertices. A textured scan is turned into
vertex colours by sampling its texture at each vertex's UV, so fine texture detail below the
vertex spacing is lost (scans are usually dense enough for a 256-pixel render).
"""
from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from .. import camera
from ..errors import ConfigError, MeshError
from .runner import Example

log = logging.getLogger(__name__)

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}
_FRONT = {"y": "z", "-y": "-z", "z": "-y", "-z": "y", "x": "z", "-x": "z"}
"""Assumed facing direction for each up axis: glTF/OBJ y-up faces +z, scanner z-up faces -y."""
DEFAULT_YAWS = (0.0, 90.0, 180.0, 270.0)


def _axis(name: str) -> np.ndarray:
    sign = -1.0 if name.startswith("-") else 1.0
    key = name.lstrip("+-")
    if key not in _AXES:
        raise ConfigError(f"--scan-up {name!r} is not an axis; use x, y, z, -x, -y or -z")
    return sign * np.asarray(_AXES[key], np.float64)


def up_rotation(up: str) -> np.ndarray:
    """Rotation (3, 3) taking file coordinates with ``up`` as the up axis into the camera frame
    (up = -y, the person's front towards the camera = -z)."""
    up = up.strip().lower().lstrip("+")
    u = _axis(up)
    f = _axis(_FRONT[up])
    src = np.stack([u, f, np.cross(u, f)], axis=1)  # columns
    ey, ez = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0])
    dst = np.stack([ey, ez, np.cross(ey, ez)], axis=1)
    return dst @ src.T


def load_scan(path: str | Path, unit: str = "m", up: str = "y") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a scan (OBJ/PLY/GLB/...) into the camera frame, centred on camera.BOX_CENTER.

    Returns (vertices (V, 3) float32 metres, faces (F, 3) int64, vertex albedo (V, 3) uint8).
    Raises MeshError for a missing or unusable file, ConfigError for a bad unit/axis.
    """
    import trimesh

    path = Path(path)
    if unit not in UNITS:
        raise ConfigError(f"--scan-unit {unit!r} is not a unit; use m, cm or mm")
    rot = up_rotation(up)
    if not path.is_file():
        raise MeshError(f"scan {path} does not exist or is not a file; pass --scan with an OBJ, PLY or GLB mesh")
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:
        raise MeshError(f"scan {path} cannot be read as a mesh ({type(exc).__name__}); use an OBJ, PLY or GLB file") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"scan {path} holds no triangles; export it as a triangle mesh (OBJ, PLY or GLB)")
    colors = _vertex_colors(mesh)
    v = np.asarray(mesh.vertices, np.float64) * UNITS[unit] @ rot.T
    if not np.isfinite(v).all():
        raise MeshError(f"scan {path} has non-finite vertex coordinates")
    lo, hi = v.min(0), v.max(0)
    height = hi[1] - lo[1]
    if not 0.3 <= height <= 3.0:
        raise MeshError(f"scan {path} is {height:.3g} m tall with --scan-unit {unit}; a person is 0.3-3 m, "
                        "so pass the right --scan-unit (m, cm, mm) or --scan-up")
    v = v - (lo + hi) / 2.0 + np.asarray(camera.BOX_CENTER)
    return v.astype(np.float32), np.asarray(mesh.faces, np.int64), colors


def _vertex_colors(mesh) -> np.ndarray:
    """(V, 3) uint8 albedo: texture sampled at the vertex UVs, vertex colours, or mid grey."""
    vis = mesh.visual
    try:
        if vis.kind == "texture":
            vis = vis.to_color()
        if vis.kind in ("vertex", "face"):
            c = np.asarray(vis.vertex_colors)[:, :3]
            if len(c) == len(mesh.vertices):
                return c.astype(np.uint8)
    except Exception as exc:  # a broken material should not stop a geometry evaluation
        log.warning("scan colours unusable (%s); using grey albedo", exc)
    log.warning("scan has no texture or vertex colours; albedo metrics compare against grey")
    return np.full((len(mesh.vertices), 3), 128, np.uint8)


def light_presets() -> list[np.ndarray]:
    """Two SH9 lights (9, 3): ambient plus a white key light from upper left / upper right."""
    from ..render.sh import sh_basis

    out = []
    for d in ((-0.5, -0.6, -0.6), (0.6, -0.4, -0.7)):  # towards the light, camera frame
        d = np.asarray(d) / np.linalg.norm(d)
        sh = 2.0 * sh_basis(d)[:, None] * np.ones((1, 3))
        sh[0] += 0.45 / 0.282095  # constant radiance 0.45
        out.append(sh)
    return out


def _yaw(vertices: np.ndarray, normals: np.ndarray, deg: float, center: np.ndarray):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about the vertical (y) axis
    return ((vertices - center) @ r.T + center).astype(np.float32), (normals @ r.T).astype(np.float32)


def scan_examples(path: str | Path, unit: str = "m", up: str = "y", yaws=DEFAULT_YAWS,
                  size: int = 256, lights: list[np.ndarray] | None = None) -> list[Example]:
    """Render a scan into evaluation examples, one per (yaw, light), named ``<stem>-yawYYY-lightL``."""
    import trimesh

    from ..render.mesh_render import render_mesh
    from ..render.sh import shading

    v, f, alb8 = load_scan(path, unit, up)
    mesh = trimesh.Trimesh(v, f, process=False)
    nrm = np.asarray(mesh.vertex_normals, np.float32)
    center = np.asarray(camera.BOX_CENTER)
    alb = alb8.astype(np.float32) / 255.0
    out = []
    for yaw in yaws:
        vy, ny = _yaw(v, nrm, float(yaw), center)
        for li, sh9 in enumerate(lights if lights is not None else light_presets()):
            shaded = np.clip(alb * shading(ny, sh9), 0.0, 1.0)
            stacked = np.concatenate([ny, alb, shaded], axis=1)
            img, mask = render_mesh(vy, f, stacked, size, size)
            to8 = lambda x: (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
            image = to8(img[..., 6:9])
            image[~mask] = 255  # white background, as square_resize pads photos
            normal = img[..., 0:3]
            normal[~mask] = 0.0
            out.append(Example(name=f"{Path(path).stem}-yaw{int(round(yaw)):03d}-light{li}", image=image,
                               albedo_front=to8(img[..., 3:6]), normal_front=normal.astype(np.float32),
                               mask=mask, vertices=vy, faces=f, mesh_albedo=alb8,
                               meta={"yaw_deg": float(yaw), "light": li, "scan": str(path)}))
    return out
