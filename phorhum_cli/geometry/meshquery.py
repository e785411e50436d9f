"""Closest points and inside tests on triangle meshes with NVIDIA warp (runs on the CPU).

trimesh's ``proximity`` is slow (~20 s per 10k points) and runs out of memory when points are
far from a dense mesh; its ray-parity ``contains`` is wrong where closed components overlap
(a garment shell over a body). warp's BVH queries with generalised winding numbers are robust
to both and take about a second per 100k points.
"""
from __future__ import annotations

import numpy as np

_K: dict = {}

WINDING_ACCURACY = 2.0
"""Default beta of warp's fast winding number (dipole approximation accuracy; larger is more
exact and slower)."""


def _kernels() -> dict:
    """Compile (once) the two BVH kernels every mesh query in phorhum uses."""
    if not _K:
        import warp as wp

        from ..io.native import init_warp

        init_warp()  # no banner (wp.config.quiet alone no longer keeps it off stdout)

        @wp.kernel
        def query(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float, accuracy: float,
                  inside: wp.array(dtype=wp.int32), closest: wp.array(dtype=wp.vec3),
                  face: wp.array(dtype=wp.int32)):
            tid = wp.tid()
            q = wp.mesh_query_point_sign_winding_number(mesh, pts[tid], max_dist, accuracy, 0.5)
            if q.result:
                inside[tid] = wp.where(q.sign < 0.0, 1, 0)
                closest[tid] = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
                face[tid] = q.face
            else:
                inside[tid] = 0
                face[tid] = -1

        @wp.kernel
        def closest_face(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                         closest: wp.array(dtype=wp.vec3), face: wp.array(dtype=wp.int32)):
            tid = wp.tid()
            q = wp.mesh_query_point_no_sign(mesh, pts[tid], max_dist)
            if q.result:
                closest[tid] = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
                face[tid] = q.face
            else:
                face[tid] = -1

        _K.update(wp=wp, query=query, closest_face=closest_face)
    return _K


class MeshQuery:
    """BVH over one mesh: vertices (V, 3), faces (F, 3).

    ``winding`` builds the winding-number data :meth:`query` and :meth:`inside` need;
    ``accuracy`` is the fast winding number's beta; ``max_dist`` bounds closest-point searches.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, winding: bool = True,
                 accuracy: float = WINDING_ACCURACY, max_dist: float = 1.0e6) -> None:
        k = _kernels()
        wp = k["wp"]
        self.accuracy, self.max_dist = float(accuracy), float(max_dist)
        self._v = wp.array(np.ascontiguousarray(vertices, dtype=np.float32), dtype=wp.vec3)
        self._f = wp.array(np.ascontiguousarray(faces, dtype=np.int32).ravel(), dtype=wp.int32)
        self.mesh = wp.Mesh(points=self._v, indices=self._f, support_winding_number=winding)

    @staticmethod
    def _points(points: np.ndarray):
        wp = _kernels()["wp"]
        return wp.array(np.ascontiguousarray(points, dtype=np.float32), dtype=wp.vec3)

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """points (N, 3) -> (inside (N,) bool: winding number > 0.5, closest point (N, 3)
        float64, closest face (N,) int64, -1 where none was found)."""
        k = _kernels()
        wp = k["wp"]
        n = len(points)
        inside = wp.zeros(n, dtype=wp.int32)
        closest = wp.zeros(n, dtype=wp.vec3)
        face = wp.zeros(n, dtype=wp.int32)
        wp.launch(k["query"], dim=n, inputs=[self.mesh.id, self._points(points), self.max_dist,
                                             self.accuracy, inside, closest, face])
        return inside.numpy().astype(bool), closest.numpy().astype(np.float64), face.numpy().astype(np.int64)

    def closest_face(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) -> (closest point (N, 3) float64, face (N,) int64, -1 where none)."""
        k = _kernels()
        wp = k["wp"]
        n = len(points)
        closest = wp.zeros(n, dtype=wp.vec3)
        face = wp.zeros(n, dtype=wp.int32)
        wp.launch(k["closest_face"], dim=n, inputs=[self.mesh.id, self._points(points), self.max_dist,
                                                    closest, face])
        return closest.numpy().astype(np.float64), face.numpy().astype(np.int64)

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) -> (distance (N,) float64, closest point (N, 3))."""
        c, f = self.closest_face(points)
        d = np.linalg.norm(c - np.asarray(points, np.float64), axis=1)
        d[f < 0] = np.inf
        return d, c

    def inside(self, points: np.ndarray) -> np.ndarray:
        """points (N, 3) -> (N,) bool: generalised winding number > 0.5."""
        return self.query(points)[0]
