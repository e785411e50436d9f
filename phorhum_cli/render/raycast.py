"""CPU ray casting of triangle meshes with Embree (embreex): first and last hits along camera
rays, with barycentric coordinates for interpolating vertex attributes.

The last hit along a ray (the "inverted z-buffer" that gives PHORHUM's back albedo) is the
first hit of the reversed ray started beyond the mesh, so both take one single-hit query.
Without embreex, trimesh's pure-Python intersector is used (30-40x slower).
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


PARALLEL_MIN_RAYS = 50_000
"""Ray batches are split over the cores only when each thread gets at least this many rays."""


def _cores() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class RayCaster:
    """Intersector over one triangle mesh: vertices (V, 3) float, faces (F, 3) int."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        # shift to the mesh centre: Embree works in float32
        self.shift = 0.5 * (self.vertices.min(0) + self.vertices.max(0))
        try:
            from embreex import mesh_construction, rtcore_scene
        except ImportError:  # pragma: no cover - embreex is a declared dependency
            log.warning("embreex not installed: ray casting falls back to trimesh's slow intersector")
            import trimesh

            self._scene = None
            self._tm = trimesh.Trimesh(self.vertices, self.faces, process=False)
            return
        self._scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self._scene, (self.vertices - self.shift).astype(np.float32),
                                       self.faces.astype(np.int32))

    def first_hits(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """Return the nearest hit of each ray: origins, dirs (N, 3) -> :class:`Hits`."""
        if self._scene is None:
            return self._first_hits_trimesh(origins, dirs)
        o = (np.asarray(origins, np.float64) - self.shift).astype(np.float32)
        d = np.asarray(dirs, dtype=np.float32)
        threads = min(_cores(), len(o) // PARALLEL_MIN_RAYS)
        if threads >= 2:
            # embreex traces a batch on one thread and releases the GIL meanwhile: split it
            # (600k rays of the README photo's bake: 0.42 s on 2 threads vs 0.80 s on one)
            parts = np.array_split(np.arange(len(o)), threads)
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(threads) as ex:
                rs = list(ex.map(lambda i: self._scene.run(o[i], d[i], output=1), parts))
            r = {k: np.concatenate([x[k] for x in rs]) for k in ("primID", "geomID", "u", "v", "tfar")}
        else:
            r = self._scene.run(o, d, output=1)
        face = r["primID"].astype(np.int64)
        hit = (r["geomID"] >= 0) & (face >= 0)
        face[~hit] = -1
        u, v = r["u"].astype(np.float64), r["v"].astype(np.float64)
        bary = np.where(hit[:, None], np.stack([1.0 - u - v, u, v], 1), 0.0)
        bary = np.clip(bary, 0.0, 1.0)
        bary[hit] /= bary[hit].sum(1, keepdims=True)
        t = np.where(hit, r["tfar"].astype(np.float64), 0.0)
        return Hits(hit, face, bary, t)

    def _first_hits_trimesh(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        import trimesh

        n = len(dirs)
        tri, ray, loc = self._tm.ray.intersects_id(origins, dirs, multiple_hits=False, return_locations=True)
        face = np.full(n, -1, dtype=np.int64)
        bary = np.zeros((n, 3))
        t = np.zeros(n)
        if len(tri):
            face[ray] = tri
            b = np.clip(trimesh.triangles.points_to_barycentric(self._tm.triangles[tri], loc), 0.0, 1.0)
            bary[ray] = b / b.sum(1, keepdims=True)
            t[ray] = np.linalg.norm(loc - origins[ray], axis=1)
        return Hits(face >= 0, face, bary, t)

    def first_and_last_hits(self, dirs: np.ndarray) -> tuple[Hits, Hits]:
        """Return (first, last) hits of camera rays from the origin: dirs (N, 3) unit."""
        origins = np.zeros_like(dirs)
        first = self.first_hits(origins, dirs)
        far = float(np.linalg.norm(self.vertices, axis=1).max()) + 1.0
        back = self.first_hits(dirs * far, -dirs)
        back.t = np.where(back.hit, far - back.t, 0.0)
        # a ray that enters the mesh also leaves it; on the rare grazing ray where only one
        # query hits, use that single hit for both layers
        only_first = first.hit & ~back.hit
        only_back = back.hit & ~first.hit
        for dst, src, sel in ((back, first, only_first), (first, back, only_back)):
            dst.face[sel], dst.bary[sel], dst.t[sel], dst.hit[sel] = src.face[sel], src.bary[sel], src.t[sel], True
        return first, back
