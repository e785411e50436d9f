"""Closest points and inside tests on triangle meshes with NVIDIA warp (runs on the CPU).

trimesh's ``proximity`` is slow (~20 s per 10k points) and runs out of memory when points are
far from a dense mesh; its ray-parity ``contains`` is wrong where closed components overlap
(a garment shell over a body). warp's BVH queries with generalised winding numbers are robust
to both and take about a second per 100k points.
"""
from __future__ import annotations

import numpy as np

_K: dict = {}


def _kernels():
    if not _K:
        import warp as wp

        wp.config.quiet = True
        wp.init()

        @wp.kernel
        def closest(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                    out: wp.array(dtype=wp.vec3), ok: wp.array(dtype=wp.int32)):
            tid = wp.tid()
            q = wp.mesh_query_point_no_sign(mesh, pts[tid], max_dist)
            if q.result:
                out[tid] = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
                ok[tid] = 1
            else:
                ok[tid] = 0

        @wp.kernel
        def winding(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                    inside: wp.array(dtype=wp.int32)):
            tid = wp.tid()
            q = wp.mesh_query_point_sign_winding_number(mesh, pts[tid], max_dist, 2.0, 0.5)
            inside[tid] = 0
            if q.result:
                if q.sign < 0.0:
                    inside[tid] = 1

        _K.update(wp=wp, closest=closest, winding=winding)
    return _K


class MeshQuery:
    """BVH over one mesh: vertices (V, 3), faces (F, 3)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, winding: bool = True) -> None:
        k = _kernels()
        wp = k["wp"]
        self._v = wp.array(np.ascontiguousarray(vertices, dtype=np.float32), dtype=wp.vec3)
        self._f = wp.array(np.ascontiguousarray(faces, dtype=np.int32).ravel(), dtype=wp.int32)
        self.mesh = wp.Mesh(points=self._v, indices=self._f, support_winding_number=winding)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) -> (distance (N,) float64, closest point (N, 3))."""
        k = _kernels()
        wp = k["wp"]
        n = len(points)
        pts = wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3)
        out = wp.zeros(n, dtype=wp.vec3)
        ok = wp.zeros(n, dtype=wp.int32)
        wp.launch(k["closest"], dim=n, inputs=[self.mesh.id, pts, 1.0e6, out, ok])
        c = out.numpy().astype(np.float64)
        d = np.linalg.norm(c - np.asarray(points, np.float64), axis=1)
        d[ok.numpy() == 0] = np.inf
        return d, c

    def inside(self, points: np.ndarray) -> np.ndarray:
        """points (N, 3) -> (N,) bool: generalised winding number > 0.5."""
        k = _kernels()
        wp = k["wp"]
        n = len(points)
        pts = wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3)
        ins = wp.zeros(n, dtype=wp.int32)
        wp.launch(k["winding"], dim=n, inputs=[self.mesh.id, pts, 1.0e6, ins])
        return ins.numpy().astype(bool)
