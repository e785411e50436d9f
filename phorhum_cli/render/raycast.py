"""CPU ray casting of triangle meshes with Embree (through trimesh/embreex): first and last
hits along camera rays, with barycentric coordinates for interpolating vertex attributes.

The last hit along a ray (the "inverted z-buffer" that gives PHORHUM's back albedo) is the
first hit of the reversed ray started beyond the mesh, so both take one single-hit query.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass
class Hits:
    """Ray hits. ``hit`` (N,) bool; for hit rays ``face`` (N,) int (-1 elsewhere),
    ``bary`` (N, 3) float barycentric weights of the face's corners, ``t`` (N,) float distance."""

    hit: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    t: np.ndarray


class RayCaster:
    """Embree intersector over one triangle mesh: vertices (V, 3) float, faces (F, 3) int."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        import trimesh

        self.mesh = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64),
                                    np.asarray(faces, dtype=np.int64), process=False)
        try:
            from trimesh.ray.ray_pyembree import RayMeshIntersector
        except ImportError:  # pragma: no cover - embreex is a declared dependency
            log.warning("embreex not installed: ray casting falls back to the slow triangle engine")
            from trimesh.ray.ray_triangle import RayMeshIntersector
        self.intersector = RayMeshIntersector(self.mesh)

    def first_hits(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """Return the nearest hit of each ray: origins, dirs (N, 3) -> :class:`Hits`."""
        n = len(dirs)
        tri, ray, loc = self.intersector.intersects_id(origins, dirs, multiple_hits=False,
                                                       return_locations=True)
        face = np.full(n, -1, dtype=np.int64)
        bary = np.zeros((n, 3))
        t = np.zeros(n)
        if len(tri):
            import trimesh

            face[ray] = tri
            b = trimesh.triangles.points_to_barycentric(self.mesh.triangles[tri], loc)
            bary[ray] = np.clip(b, 0.0, 1.0) / np.clip(b, 0.0, 1.0).sum(1, keepdims=True)
            t[ray] = np.linalg.norm(loc - origins[ray], axis=1)
        return Hits(face >= 0, face, bary, t)

    def first_and_last_hits(self, dirs: np.ndarray) -> tuple[Hits, Hits]:
        """Return (first, last) hits of camera rays from the origin: dirs (N, 3) unit."""
        origins = np.zeros_like(dirs)
        first = self.first_hits(origins, dirs)
        far = float(np.linalg.norm(self.mesh.vertices, axis=1).max()) + 1.0
        back = self.first_hits(dirs * far, -dirs)
        back.t = np.where(back.hit, far - back.t, 0.0)
        # a ray that enters the mesh also leaves it; on the rare grazing ray where only one
        # query hits, use that single hit for both layers
        only_first = first.hit & ~back.hit
        only_back = back.hit & ~first.hit
        for dst, src, sel in ((back, first, only_first), (first, back, only_back)):
            dst.face[sel], dst.bary[sel], dst.t[sel], dst.hit[sel] = src.face[sel], src.bary[sel], src.t[sel], True
        return first, back
