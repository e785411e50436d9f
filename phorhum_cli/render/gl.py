"""Rasterise coloured meshes under a pinhole camera with pyrender (offscreen OpenGL, EGL).

Inputs live in phorhum's camera frame (x right, y down, z forward; camera at the origin);
pyrender's camera looks down -z with y up, so vertices are mapped by diag(1, -1, -1).
Colours are shown as given (FLAT: the shading is already in them). Each mesh is rendered on its
own and the nearest depth wins per pixel, which resolves occlusion and yields per-mesh
visibility masks at once. Without a working GL, an Embree ray caster gives the same result.
"""
from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass
class Pinhole:
    """Pinhole intrinsics in pixels (square pixels, principal point at the image centre)."""

    width: int
    height: int
    focal: float
    """Focal length in pixels."""

    def rays(self) -> np.ndarray:
        """(H, W, 3) ray directions with z = 1 through every pixel centre (camera frame)."""
        j = np.arange(self.width) + 0.5 - self.width / 2.0
        i = np.arange(self.height) + 0.5 - self.height / 2.0
        jj, ii = np.meshgrid(j, i)
        return np.stack([jj / self.focal, ii / self.focal, np.ones_like(jj)], -1)


@dataclass
class Layers:
    """A depth-resolved render of several meshes."""

    color: np.ndarray
    """(H, W, 3) float32 in [0, 1]: the nearest mesh's colour (0 where none)."""
    depth: np.ndarray
    """(H, W) float32 camera z of the nearest surface, inf where none."""
    ids: np.ndarray
    """(H, W) int: index of the visible mesh, -1 where none."""
    layer_colors: list
    """Per mesh (H, W, 3) float32 colour of that mesh rendered alone."""


def _pyrender():
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


def _render_gl(meshes, cam: Pinhole):
    import trimesh

    pyrender = _pyrender()
    r = pyrender.OffscreenRenderer(cam.width, cam.height)
    try:
        out = []
        flip = np.array([1.0, -1.0, -1.0])
        for v, f, c in meshes:
            m = trimesh.Trimesh(np.asarray(v, np.float64) * flip, np.asarray(f), process=False)
            rgba = np.concatenate([(np.clip(c, 0, 1) * 255 + 0.5).astype(np.uint8),
                                   np.full((len(c), 1), 255, np.uint8)], 1)
            m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=rgba)
            # Flip x/y sign flips winding; the renderer culls nothing for FLAT + double-sided.
            scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[1.0, 1.0, 1.0])
            mesh = pyrender.Mesh.from_trimesh(m, smooth=False)
            for p in mesh.primitives:
                if p.material is not None:
                    p.material.doubleSided = True
            scene.add(mesh)
            scene.add(pyrender.IntrinsicsCamera(cam.focal, cam.focal, cam.width / 2.0, cam.height / 2.0,
                                                znear=0.05, zfar=1000.0), pose=np.eye(4))
            col, dep = r.render(scene, flags=pyrender.RenderFlags.RGBA | pyrender.RenderFlags.FLAT)
            d = np.where(dep > 0, dep, np.inf).astype(np.float32)
            out.append((col[..., :3].astype(np.float32) / 255.0, d))
        return out
    finally:
        r.delete()


def _render_raycast(meshes, cam: Pinhole):
    import trimesh

    rays = cam.rays().reshape(-1, 3)
    dirs = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    out = []
    for v, f, c in meshes:
        mesh = trimesh.Trimesh(np.asarray(v, np.float64), np.asarray(f), process=False)
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
            isect = RayMeshIntersector(mesh)
        except Exception:  # noqa: BLE001 - embreex missing
            from trimesh.ray.ray_triangle import RayMeshIntersector
            isect = RayMeshIntersector(mesh)
        tri, ray, loc = isect.intersects_id(np.zeros_like(dirs), dirs, multiple_hits=False, return_locations=True)
        col = np.zeros((len(dirs), 3), np.float32)
        dep = np.full(len(dirs), np.inf, np.float32)
        if len(tri):
            bary = trimesh.triangles.points_to_barycentric(mesh.triangles[tri], loc)
            fv = np.asarray(f)[tri]
            col[ray] = (np.asarray(c, np.float32)[fv] * bary[:, :, None]).sum(1)
            dep[ray] = loc[:, 2]
        out.append((col.reshape(cam.height, cam.width, 3), dep.reshape(cam.height, cam.width)))
    return out


def render_layers(meshes: list[tuple[np.ndarray, np.ndarray, np.ndarray]], cam: Pinhole,
                  backend: str = "auto") -> Layers:
    """Render meshes [(vertices (V, 3), faces (F, 3), colours (V, 3) [0, 1])] -> Layers.

    backend: ``gl`` (pyrender/EGL), ``raycast`` (Embree) or ``auto`` (GL, else ray casting).
    """
    if backend not in ("auto", "gl", "raycast"):
        raise ValueError(f"backend {backend!r} must be auto, gl or raycast")
    per = None
    if backend in ("auto", "gl"):
        try:
            per = _render_gl(meshes, cam)
        except Exception as exc:  # noqa: BLE001 - no GL context, missing libEGL, ...
            if backend == "gl":
                raise
            log.warning("pyrender offscreen rendering failed (%s); using the Embree ray caster", exc)
    if per is None:
        per = _render_raycast(meshes, cam)
    H, W = cam.height, cam.width
    if not per:
        return Layers(np.zeros((H, W, 3), np.float32), np.full((H, W), np.inf, np.float32),
                      np.full((H, W), -1), [])
    depths = np.stack([d for _, d in per])  # (n, H, W)
    ids = np.argmin(depths, axis=0)
    depth = np.take_along_axis(depths, ids[None], 0)[0]
    ids = np.where(np.isfinite(depth), ids, -1)
    color = np.zeros((H, W, 3), np.float32)
    for k, (c, _) in enumerate(per):
        color[ids == k] = c[ids == k]
    return Layers(color=color, depth=depth, ids=ids, layer_colors=[c for c, _ in per])
