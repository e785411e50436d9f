"""The body as a field: signed distance to a posed Anny body and where on the body a point is.

The body-conditioned SDF (``ModelConfig.prior == "body"``) is ``d_body(x) + f(...)``; f sees,
besides the paper's inputs, the body features of this module at x:

* ``d``  signed distance to the body (m), negative inside, clamped to +-``max_dist``;
* ``n``  the body's normal at the nearest body point (camera frame);
* ``r``  that point's position on the rest-pose, mean-shape body (Anny's A-pose, metres,
         centred): the same for a sleeve whatever the arm's pose, so garments are learnt once.

Closest points come from Warp's BVH (``wp.mesh_query_point``; inside or outside by a majority
vote of three axis-aligned rays, as Warp documents it; the posed Anny body is watertight). The
distance stays differentiable in x without differentiating Warp: ``d = sign * |x - c|`` with the
closest point c held fixed, whose gradient is the exact distance gradient.

``n`` and ``r`` jump where the nearest point jumps from one body part to another (under an arm,
between the legs), and f with them. With ``ModelConfig.body_blend`` the body's faces carry five
part labels (:func:`part_of_faces`) and :meth:`BodySDF.features_pair` also gives the features of
the nearest point on the second-nearest part, which the network blends in across the jump.
"""
from __future__ import annotations

import threading

import numpy as np
import torch

N_FEATURES = 7
"""Channels of :meth:`BodySDF.features`: d, n (3), r (3)."""

_K: dict = {}
_K_LOCK = threading.Lock()  # the prefetch thread may be defining the kernel when the fit's caller needs it
PARALLEL_MIN_POINTS = 8192
"""Closest-point queries are split over threads only when each thread gets at least this many."""
_POOL: dict = {}


def _pool(threads: int):
    """A thread pool of ``threads`` workers, made once per size and process (a forked data
    loader worker must not inherit its parent's pool: its threads do not survive the fork)."""
    import os

    key = (os.getpid(), threads)
    if key not in _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL[key] = ThreadPoolExecutor(threads, thread_name_prefix="body-closest")
    return _POOL[key]


def _kernel():
    with _K_LOCK:
        return _kernel_locked()


def _kernel_locked():
    if not _K:
        import warp as wp

        from ..io.native import init_warp

        init_warp()

        @wp.kernel
        def closest_attributes(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                               faces: wp.array(dtype=wp.int32), verts: wp.array(dtype=wp.vec3),
                               normals: wp.array(dtype=wp.vec3), canonical: wp.array(dtype=wp.vec3),
                               c_out: wp.array(dtype=wp.vec3), n_out: wp.array(dtype=wp.vec3),
                               r_out: wp.array(dtype=wp.vec3), sign: wp.array(dtype=wp.float32),
                               hit: wp.array(dtype=wp.int32)):
            # the closest point with the body's normal and rest-pose coordinates interpolated there
            tid = wp.tid()
            p = pts[tid]
            q = wp.mesh_query_point(mesh, p, max_dist)
            if q.result:
                i0 = faces[3 * q.face]
                i1 = faces[3 * q.face + 1]
                i2 = faces[3 * q.face + 2]
                w2 = 1.0 - q.u - q.v
                c_out[tid] = q.u * verts[i0] + q.v * verts[i1] + w2 * verts[i2]
                nrm = q.u * normals[i0] + q.v * normals[i1] + w2 * normals[i2]
                n_out[tid] = nrm / wp.max(wp.length(nrm), 1.0e-9)
                r_out[tid] = q.u * canonical[i0] + q.v * canonical[i1] + w2 * canonical[i2]
                sign[tid] = q.sign
                hit[tid] = q.face + 1  # the nearest face + 1 (0: none)
            else:
                c_out[tid] = p
                n_out[tid] = wp.vec3(0.0, 0.0, 0.0)
                r_out[tid] = wp.vec3(0.0, 0.0, 0.0)
                sign[tid] = 1.0
                hit[tid] = 0

        @wp.func
        def _attr(faces: wp.array(dtype=wp.int32), base: int, u: float, v: float, a: wp.array(dtype=wp.vec3)):
            w2 = wp.float32(1.0) - u - v  # (wp named here puts it in the function's closure, which
            # Warp reads the string annotations of this module's `from __future__ import annotations` in)
            return u * a[faces[base]] + v * a[faces[base + 1]] + w2 * a[faces[base + 2]]

        @wp.kernel
        def nearest_other_part(meshes: wp.array(dtype=wp.uint64), offsets: wp.array(dtype=wp.int32),
                               faces: wp.array(dtype=wp.int32), verts: wp.array(dtype=wp.vec3),
                               normals: wp.array(dtype=wp.vec3), canonical: wp.array(dtype=wp.vec3),
                               pts: wp.array(dtype=wp.vec3), radius: wp.array(dtype=wp.float32),
                               skip: wp.array(dtype=wp.int32), c_out: wp.array(dtype=wp.vec3),
                               n_out: wp.array(dtype=wp.vec3), r_out: wp.array(dtype=wp.vec3),
                               d_out: wp.array(dtype=wp.float32)):
            # the closest point of the body parts (meshes over the body's vertices, each with its
            # own faces: faces[3 * offsets[k]:] for part k) other than part skip[tid], within
            # radius[tid], unsigned; d 1e9 where there is none. Each part is searched only closer
            # than the best so far, and the point's own part (the nearest, known from the body's
            # closest-point query) not at all: 0.04 s instead of 0.17 s for the example photo's
            # 98k candidates, on one thread, when every part was searched for the two nearest.
            tid = wp.tid()
            p = pts[tid]
            d0 = radius[tid]
            b0 = int(-1)
            u0 = float(0.0)
            v0 = float(0.0)
            for k in range(meshes.shape[0]):
                if k != skip[tid]:
                    q = wp.mesh_query_point_no_sign(meshes[k], p, d0)
                    if q.result:
                        base = 3 * (offsets[k] + q.face)
                        d = wp.length(p - _attr(faces, base, q.u, q.v, verts))
                        if d < d0:
                            d0 = d
                            b0 = base
                            u0 = q.u
                            v0 = q.v
            if b0 >= 0:
                c_out[tid] = _attr(faces, b0, u0, v0, verts)
                nrm = _attr(faces, b0, u0, v0, normals)
                n_out[tid] = nrm / wp.max(wp.length(nrm), 1.0e-9)
                r_out[tid] = _attr(faces, b0, u0, v0, canonical)
                d_out[tid] = d0
            else:
                c_out[tid] = p
                n_out[tid] = wp.vec3(0.0, 0.0, 0.0)
                r_out[tid] = wp.vec3(0.0, 0.0, 0.0)
                d_out[tid] = 1.0e9

        _K.update(wp=wp, closest_attributes=closest_attributes, nearest_other_part=nearest_other_part)
    return _K


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3)."""
    v = np.asarray(vertices, np.float64)
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


class BodySDF:
    """One posed body: vertices (V, 3) camera frame, faces (F, 3), canonical (V, 3) rest-pose
    coordinates of every vertex. ``max_dist`` (m) bounds the search; points farther from the
    body count as outside at distance ``max_dist`` (no body part is thicker than 2 x 0.3 m; with
    the network's residual bounded by ModelConfig.body_residual < max_dist, they stay outside)."""

    forward: np.ndarray | None = None
    """(3,) the way the body faces in the camera frame, when made from its parameters (body_sdf)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, canonical: np.ndarray, max_dist: float = 0.3) -> None:
        k = _kernel()
        wp = k["wp"]
        self.vertices = np.ascontiguousarray(vertices, np.float32)
        self.faces = np.ascontiguousarray(faces, np.int32)
        self.normals = vertex_normals(self.vertices, self.faces).astype(np.float32)
        self.canonical = np.ascontiguousarray(canonical, np.float32)
        self.max_dist = float(max_dist)
        self._v = wp.array(self.vertices, dtype=wp.vec3)
        self._f = wp.array(self.faces.ravel(), dtype=wp.int32)
        self._n = wp.array(self.normals, dtype=wp.vec3)
        self._r = wp.array(self.canonical, dtype=wp.vec3)
        self.mesh = wp.Mesh(points=self._v, indices=self._f)
        self._parts: list = []

    def set_parts(self, face_part: np.ndarray) -> None:
        """Label every face (F,) int with its body part (:func:`part_of_faces`), so that
        :meth:`other_part` can find the nearest point on another part than the nearest one."""
        wp = _kernel()["wp"]
        face_part = np.asarray(face_part).reshape(-1)
        if len(face_part) != len(self.faces):
            raise ValueError(f"{len(face_part)} part labels for {len(self.faces)} faces")
        self._parts = []  # (faces (wp), mesh) per part, kept alive for the meshes
        order, offsets = [], [0]
        labels = np.unique(face_part)
        self._face_part = np.searchsorted(labels, face_part).astype(np.int32)  # (F,) index of its part
        for k in labels:
            f = np.flatnonzero(face_part == k)
            order.append(f)
            offsets.append(offsets[-1] + len(f))
            fa = wp.array(np.ascontiguousarray(self.faces[f]).ravel(), dtype=wp.int32)
            self._parts.append((fa, wp.Mesh(points=self._v, indices=fa)))
        self._part_faces = wp.array(np.ascontiguousarray(self.faces[np.concatenate(order)]).ravel(), dtype=wp.int32)
        self._part_offsets = wp.array(np.asarray(offsets[:-1], np.int32), dtype=wp.int32)
        self._part_meshes = wp.array(np.array([m.id for _, m in self._parts], np.uint64), dtype=wp.uint64)
        # per face, a lower bound of the distance from any of its points to another part: a point
        # whose nearest body point c lies on the face, at distance d, has another part within
        # d + blend only if that part lies within 2 d + blend of c (triangle inequality)
        other = self.other_part(self.vertices, np.zeros(len(self.vertices), np.float32), self.max_dist)[3]
        f = self.faces
        edge = np.max([np.linalg.norm(self.vertices[f[:, i]] - self.vertices[f[:, (i + 1) % 3]], axis=1)
                       for i in range(3)], axis=0)
        self._face_reach = np.maximum(other[f].min(1) - edge, 0.0).astype(np.float32)

    @property
    def has_parts(self) -> bool:
        """Whether :meth:`set_parts` gave it two parts or more."""
        return len(self._parts) > 1

    def other_part(self, points: np.ndarray, near: np.ndarray, within: float, exclude: np.ndarray | None = None
                   ) -> tuple[np.ndarray, ...]:
        """The nearest point on another body part than the nearest one, for points (N, 3) whose
        distance to the body is ``near`` (N,): -> (closest point, normal, canonical (N, 3),
        distance (N,)), the distance 1e9 (and the point's own position) where no other part lies
        within ``near + within``. Between two parts (under an arm, between the legs) the body's
        nearest point jumps from one to the other; this is the point on the other side of that
        jump. ``exclude`` (N,) int: the part (index into the parts :meth:`set_parts` made, in
        label order) each point's nearest body point lies on, when the caller knows it (default:
        the part of its nearest face, from the body's closest-point query); where two parts are
        exactly as near, that is the one the query returned, and this point lies on the other."""
        k = _kernel()
        wp = k["wp"]
        p = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
        radius = (np.abs(np.asarray(near, np.float32).reshape(-1)) + np.float32(within)).astype(np.float32)
        if len(p) == 0 or len(self._parts) < 2:
            z = np.zeros((len(p), 3), np.float32)
            return p.copy(), z, z.copy(), np.full(len(p), 1e9, np.float32)
        if exclude is None:
            face = self._closest_faces(p)[5]
            exclude = np.where(face >= 0, self._face_part[np.maximum(face, 0)], -1)
        skip = np.ascontiguousarray(exclude, np.int32).reshape(-1)

        def run(chunk: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, ...]:
            q, rad, sk = chunk
            m = len(q)
            out = [wp.empty(m, dtype=wp.vec3) for _ in range(3)]
            dist = wp.empty(m, dtype=wp.float32)
            wp.launch(k["nearest_other_part"], dim=m,
                      inputs=[self._part_meshes, self._part_offsets, self._part_faces, self._v, self._n, self._r,
                              wp.array(q, dtype=wp.vec3), wp.array(rad, dtype=wp.float32),
                              wp.array(sk, dtype=wp.int32), *out, dist])
            return tuple(o.numpy() for o in (*out, dist))

        threads = min(torch.get_num_threads(), len(p) // PARALLEL_MIN_POINTS)
        if threads < 2:
            return run((p, radius, skip))
        parts = list(_pool(threads).map(run, zip(np.array_split(p, threads), np.array_split(radius, threads),
                                                 np.array_split(skip, threads))))
        return tuple(np.concatenate([x[i] for x in parts]) for i in range(4))

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """points (N, 3) -> (closest point (N, 3), normal (N, 3), canonical (N, 3), sign (N,),
        hit (N,) bool); points beyond max_dist get their own position, a zero normal, zero
        canonical coordinates, sign +1 and hit False."""
        return self._closest_faces(points)[:5]

    def _closest_faces(self, points: np.ndarray) -> tuple[np.ndarray, ...]:
        """:meth:`closest`'s five and the index (N,) int of the nearest face (-1 where none)."""
        n = len(points)
        p = np.ascontiguousarray(points, np.float32).reshape(-1, 3)
        if n == 0:
            z = np.zeros((0, 3), np.float32)
            return z, z, z, np.zeros(0, np.float32), np.zeros(0, bool), np.zeros(0, np.int64)
        finite = np.isfinite(p).all(1)
        if not finite.all():  # a ray that left the volume: never hand Warp's BVH a NaN
            p = np.where(finite[:, None], p, np.float32(1e3))
        c, nrm, can, sign, face1 = self._query(p)
        return c, nrm, can, sign, face1 > 0, face1.astype(np.int64) - 1

    def rest_coordinates(self, points: np.ndarray) -> np.ndarray:
        """points (N, 3) -> (N, 3) float32: the rest-pose (canonical) coordinates of the body's
        nearest point, NaN rows beyond ``max_dist`` (where the photo albedo matches colours on
        the body: ``PhotoAlbedo(body_canonical=...)``)."""
        _, _, can, _, hit = self.closest(points)
        return np.where(hit[:, None], can, np.nan).astype(np.float32)

    def _query(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Warp's closest-point query with the attributes interpolated in the same kernel: p (N, 3)
        float32 -> (closest point, normal, canonical (N, 3) float32, sign (N,) float32, nearest
        face + 1 (N,) int32, 0 where none). Warp runs CPU kernels on one thread, but releases
        the GIL: large queries are split over torch's thread count (the meshing's body distances
        were a fifth of its time on one core). The barycentric interpolation runs in the kernel,
        not in numpy on the calling thread (0.3 s of the octree's and colour pass's ~1.5 s of
        body features for the example photo, on one core)."""
        k = _kernel()
        wp = k["wp"]

        def run(q: np.ndarray) -> tuple[np.ndarray, ...]:
            m = len(q)
            out = [wp.empty(m, dtype=wp.vec3) for _ in range(3)]
            sign = wp.empty(m, dtype=wp.float32)
            hit = wp.empty(m, dtype=wp.int32)
            wp.launch(k["closest_attributes"], dim=m,
                      inputs=[self.mesh.id, wp.array(q, dtype=wp.vec3), self.max_dist, self._f, self._v,
                              self._n, self._r, *out, sign, hit])
            return (*(o.numpy() for o in out), sign.numpy(), hit.numpy())

        threads = min(torch.get_num_threads(), len(p) // PARALLEL_MIN_POINTS)
        if threads < 2:
            return run(p)
        parts = list(_pool(threads).map(run, np.array_split(p, threads)))
        return tuple(np.concatenate([r[i] for r in parts]) for i in range(5))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance to the body at points (N, 3) -> (N,) float32, clamped to +-max_dist
        like the ``d`` of :meth:`features` (1-Lipschitz: what the octree's body band needs)."""
        c, _, _, s, hit = self.closest(points)
        d = s * np.linalg.norm(np.asarray(points, np.float32).reshape(-1, 3) - c, axis=1)
        return np.where(hit, np.clip(d, -self.max_dist, self.max_dist), self.max_dist).astype(np.float32)

    def features(self, points: torch.Tensor) -> torch.Tensor:
        """Body features at points (N, 3) -> (N, 7): [d, n, r]; d is differentiable in points."""
        return self._features(points, *self.closest(points.detach().cpu().numpy()))

    def features_pair(self, points: torch.Tensor, blend: float
                      ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor | None]:
        """Body features at points (N, 3) of the nearest body point, as :meth:`features`, and of
        the nearest point on the second-nearest part where that is within ``blend`` metres of
        as near (:meth:`other_part`): -> (features (N, 7), other (M, 7) or None, index (M,) of the
        points that have one, long). The other's ``d`` carries the body's sign at the point and
        the distance to that other point (differentiable in points)."""
        pts = points.detach().cpu().numpy()
        c, nrm, can, s, hit, face = self._closest_faces(pts)
        feats = self._features(points, c, nrm, can, s, hit)
        if blend <= 0 or not self.has_parts:
            return feats, None, None
        near = feats[:, 0].detach().abs().cpu().numpy()
        # only where another part can be that near (``_face_reach``): the same result, less work
        cand = np.flatnonzero(hit & (self._face_reach[np.maximum(face, 0)] <= 2.0 * near + blend))
        if len(cand) == 0:
            return feats, None, None
        c2, n2, r2, d2 = self.other_part(pts[cand], near[cand], blend, exclude=self._face_part[face[cand]])
        keep = d2 < 1e8
        sel = cand[keep]
        if len(sel) == 0:
            return feats, None, None
        c2, n2, r2 = (a[keep] for a in (c2, n2, r2))
        idx = torch.from_numpy(sel).to(points.device)
        other = self._features(points[idx], c2, n2, r2, s[sel], hit[sel])
        return feats, other, idx

    def _features(self, points: torch.Tensor, c: np.ndarray, nrm: np.ndarray, can: np.ndarray, s: np.ndarray,
                  hit: np.ndarray) -> torch.Tensor:
        dev, dt = points.device, points.dtype
        c_t = torch.from_numpy(c).to(dev, dt)
        s_t = torch.from_numpy(s).to(dev, dt)
        far = torch.from_numpy(~hit).to(dev)
        n_t = torch.from_numpy(nrm).to(dev, dt)
        off = points - c_t
        # not off.norm(): its gradient at a zero offset (a far point, c = x) is NaN, and NaN
        # survives torch.where into the sphere tracer's hits (grid_sample then crashes)
        dist = ((off * off).sum(-1) + 1e-20).sqrt()
        # on (or within 0.1 mm of) the surface |x - c| has no gradient: use the tangent plane
        d = torch.where(dist > 1e-4, s_t * dist.clamp(min=1e-9), (off * n_t).sum(-1))
        d = torch.where(far, torch.full_like(d, self.max_dist), d.clamp(-self.max_dist, self.max_dist))
        return torch.cat([d[:, None], n_t, torch.from_numpy(can).to(dev, dt)], dim=1)


def body_sdf(body, params, depth_normalise: bool = True) -> BodySDF:
    """The BodySDF of a BodyParams (``body`` an :class:`~phorhum_cli.body.model.AnnyBody`).

    ``depth_normalise`` scales the body about the camera centre so that its placement is at
    camera.SUBJECT_DISTANCE, the way training normalises every example
    (``train.data.depth_scale``): the distance of a person from one photo is ambiguous with
    their size, and the network reconstructs everyone "as if at 2.8 m"."""
    from .. import camera

    v = body.mesh(params)
    if depth_normalise:
        z = float(np.asarray(params.translation)[2])
        if z > 0.5:
            v = v * (camera.SUBJECT_DISTANCE / z)
    out = BodySDF(v, body.faces, canonical_coordinates(body))
    out.set_parts(part_of_faces(body))
    out.forward = np.asarray(params.forward, np.float64)
    return out


PARTS = ("torso", "arm.L", "arm.R", "leg.L", "leg.R")
"""Body parts of :func:`part_of_faces`: head, neck, spine, pelvis, clavicles and shoulders make the torso."""
_ARM = ("upperarm", "lowerarm", "wrist", "finger", "metacarpal")
_LEG = ("upperleg", "lowerleg", "foot", "toe")


def part_of_bone(name: str) -> int:
    """Index into :data:`PARTS` of an Anny bone name."""
    side = 1 if name.endswith(".L") else 2 if name.endswith(".R") else 0
    if side and name.startswith(_ARM):
        return side
    if side and name.startswith(_LEG):
        return side + 2
    return 0


def part_of_faces(body) -> np.ndarray:
    """(F,) int: the body part (:data:`PARTS`) of each face of the Anny body, the part of the bone
    that moves most of its first vertex (Anny's skinning weights; cached on ``body``)."""
    if getattr(body, "_face_part", None) is None:
        bone_part = np.array([part_of_bone(b) for b in body.bone_labels])
        vertex_part = bone_part[body.lbs_dense.argmax(1).cpu().numpy()]
        body._face_part = vertex_part[np.asarray(body.faces)[:, 0]]
    return body._face_part


def prepare(device: str | torch.device = "cpu") -> None:
    """Set up once per process what every body-prior reconstruction needs, ahead of time: the
    Anny body (Anny's cached model, ~0.1 s), its canonical coordinates and Warp's start-up with
    the closest-point kernel's module (Warp loads it at the first launch). Idempotent and safe
    from a worker thread (``pipeline.reconstruct`` runs it beside detection). The body comes
    first and does not need Warp (``AnnyBody``: Anny without its Warp skinning), so the fit can
    start while Warp's import (~0.8 s) and the kernel follow here."""
    from .model import get_body

    body = get_body(device)
    can = canonical_coordinates(body)
    BodySDF(can, body.faces, can).closest(np.zeros((1, 3), np.float32))


def canonical_coordinates(body) -> np.ndarray:
    """(V, 3) rest-pose (A-pose) vertices of the mean-shape body, centred, metres (cached)."""
    if getattr(body, "_canonical", None) is None:
        from .params import BodyParams

        v = body.mesh(BodyParams(phenotype={}, bone_rotvecs={}, rotation=np.eye(3), translation=np.zeros(3)))
        body._canonical = (v - 0.5 * (v.min(0) + v.max(0))).astype(np.float32)
    return body._canonical


def body_sdf_of_result(result_dir) -> BodySDF:
    """The BodySDF a body-prior reconstruction in ``result_dir`` was made around (its body.json),
    in the frame of its surface.npz; MeshError if the result has no body."""
    from pathlib import Path

    from ..errors import MeshError
    from .model import get_body
    from .params import read_body

    path = Path(result_dir) / "body.json"
    if not path.exists():
        raise MeshError(f"{result_dir} has no body.json, but its network reconstructs around a fitted body; "
                        "re-run `phorhum reconstruct` (or `phorhum fit IMAGE -o` its parent folder)")
    params, _ = read_body(path)
    return body_sdf(get_body(), params)
