"""UV atlases: decimation before unwrapping (quadric), xatlas charts, a texel rasteriser, seam dilation.

UV convention (OpenGL / glTF via trimesh): u to the right, v up; texel (row i, column j) of an
S x S texture has its centre at u = (j + 0.5) / S, v = 1 - (i + 0.5) / S.
"""
from __future__ import annotations

import logging
import time

import numpy as np

log = logging.getLogger(__name__)


def quadric_decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int,
                     values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Return a mesh with ``target_faces`` faces by quadric edge collapse (Garland & Heckbert;
    ``fast-simplification`` through trimesh), falling back to :func:`cluster_decimate` when it is
    not installed.

    vertices (V, 3), faces (F, 3), values (V, C) optional per-vertex data, taken from the
    nearest input vertex -> (vertices (V', 3) float64, faces (F', 3) int64, values (V', C) or None).
    On a 92k-face reconstruction at 10k faces the surface stays within 0.4 mm of the input on
    average (99 %: 2.1 mm), half the error of vertex clustering at the same count (README).
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if len(f) <= target_faces:
        return v, f, values
    try:
        import fast_simplification  # noqa: F401  (trimesh's quadric decimation needs it)
    except ImportError:
        log.warning("fast-simplification is not installed; decimating by vertex clustering")
        return cluster_decimate(v, f, target_faces, values)
    import trimesh
    from scipy.spatial import cKDTree

    m = trimesh.Trimesh(v, f, process=False).simplify_quadric_decimation(face_count=int(target_faces))
    nv, nf = np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)
    nval = None
    if values is not None:
        nval = np.asarray(values, np.float64)[cKDTree(v).query(nv)[1]]
    return nv, nf, nval


def cluster_decimate(vertices: np.ndarray, faces: np.ndarray, target_faces: int,
                     values: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Return a mesh with about ``target_faces`` faces by vertex clustering on a uniform grid.

    vertices (V, 3), faces (F, 3), values (V, C) optional per-vertex data (averaged per cluster)
    -> (vertices (V', 3) float64, faces (F', 3) int64, values (V', C) or None).
    The fallback of :func:`quadric_decimate`: vectorised, and for marching-cubes meshes, whose
    triangles are nearly uniform, a cell of about twice the edge length keeps the shape within
    half a cell.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if len(f) <= target_faces:
        return v, f, values
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    # A surface of area A sampled on cells of side c has about A / c^2 vertices, 2 A / c^2 faces.
    cell = np.sqrt(2.0 * area / max(target_faces, 16))
    for _ in range(6):
        nv, nf, nval = _cluster(v, f, cell, values)
        if len(nf) <= 1.15 * target_faces:
            break
        cell *= np.sqrt(len(nf) / target_faces)
    return nv, nf, nval


def _cluster(v, f, cell, values):
    keys = np.floor((v - v.min(0)) / cell).astype(np.int64)  # (V, 3)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    n = int(inv.max()) + 1
    counts = np.bincount(inv, minlength=n).astype(np.float64)
    nv = np.stack([np.bincount(inv, weights=v[:, k], minlength=n) for k in range(3)], 1) / counts[:, None]
    nf = inv[f]  # (F, 3)
    ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[ok]
    # Two faces on the same three clusters: keep one (the first, so winding is kept).
    _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
    nf = nf[np.sort(first)]
    nval = None
    if values is not None:
        val = np.asarray(values, np.float64)
        nval = np.stack([np.bincount(inv, weights=val[:, k], minlength=n) for k in range(val.shape[1])],
                        1) / counts[:, None]
    used = np.unique(nf)
    remap = np.full(n, -1, np.int64)
    remap[used] = np.arange(len(used))
    return nv[used], remap[nf], None if nval is None else nval[used]


UNWRAP_PART_FACES = 1250
"""Faces per part of :func:`unwrap`'s split (at most ``UNWRAP_MAX_PARTS`` parts)."""
UNWRAP_MAX_PARTS = 8


def unwrap(vertices: np.ndarray, faces: np.ndarray, size: int, padding: int = 4,
           parts: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return xatlas charts packed into an S x S atlas: (vmap (W,), faces (F, 3), uv (W, 2)).

    ``vmap`` maps each atlas vertex to its source vertex (seams split vertices); the faces keep
    the input's order.

    ``parts`` (None: one per ``UNWRAP_PART_FACES`` faces, at most ``UNWRAP_MAX_PARTS``): the
    mesh is cut into that many bands of equal face count along its longest axis and each band
    is added to the atlas as its own mesh. xatlas segments meshes in parallel (its own task
    threads) and its chart growing costs more than linearly in the faces of a mesh: 10k faces
    of the README photo's body unwrap in 1.1-1.3 s as 8 bands against 3.2-4.4 s whole
    (2 cores), with 163 charts instead of 131 and the same atlas use (0.66 vs 0.64). A band's
    edge is one more chart seam, baked from the same surface on both sides like every other.
    """
    import xatlas

    t = time.perf_counter()
    v = np.asarray(vertices, np.float32)
    fc = np.asarray(faces, np.int64)
    k = parts if parts is not None else min(UNWRAP_MAX_PARTS, max(1, len(fc) // UNWRAP_PART_FACES))
    k = max(1, min(int(k), len(fc)))
    cent = v[fc].mean(1)  # (F, 3)
    axis = int(np.argmax(np.ptp(v, axis=0))) if len(v) else 0
    order = np.argsort(cent[:, axis], kind="stable")
    band = np.empty(len(fc), np.int64)
    band[order] = np.arange(len(fc)) * k // max(len(fc), 1)  # equal face counts per band
    atlas = xatlas.Atlas()
    members = []
    for b in range(k):
        sel = np.flatnonzero(band == b)
        used, local = np.unique(fc[sel], return_inverse=True)
        atlas.add_mesh(v[used], local.reshape(-1, 3).astype(np.uint32))
        members.append((sel, used))
    co = xatlas.ChartOptions()
    co.max_iterations = 1  # the default 1 already; more refines charts for little gain
    po = xatlas.PackOptions()
    po.resolution = int(size)
    po.padding = int(padding)
    po.bilinear = True
    po.bruteForce = False
    po.blockAlign = True  # aligns charts to 4x4 blocks: packing ~1.7x faster here, same coverage
    atlas.generate(co, po)
    vmaps, out_f, uvs, base = [], np.empty((len(fc), 3), np.int64), [], 0
    for b, (sel, used) in enumerate(members):
        vm, f, uv = atlas[b]
        vmaps.append(used[vm.astype(np.int64)])
        out_f[sel] = f.astype(np.int64) + base
        uvs.append(uv.astype(np.float64))
        base += len(vm)
    log.info("xatlas: %d faces in %d bands -> %d charts in %.1f s", len(fc), k, atlas.chart_count,
             time.perf_counter() - t)
    return np.concatenate(vmaps), out_f, np.concatenate(uvs)


RASTER_CHUNK = 2000
"""Faces per vectorised batch of the UV rasterisers. 20,000 until 2026-12-21: each batch's
(face, texel) arrays then ran to tens of MB, and on ``reconstruct --texture``'s worker thread
(whose glibc heap is unmapped whenever it empties) every batch faulted them in again: the
1024² query grid of the README photo's atlas took 0.63 s, 0.74 s of it system time, against
0.28 s and 0.08 s in batches of 2,000 (the same texels and barycentrics; on the main thread
0.29-0.38 s either way)."""


def rasterize_uv(uv: np.ndarray, faces: np.ndarray, size: int, chunk: int = RASTER_CHUNK
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Return which face covers each texel centre and where: (face (S, S) int64, -1 = none;
    bary (S, S, 3) float32).

    uv (W, 2) in [0, 1], faces (F, 3) into uv. Vectorised over (face, texel-in-bbox) pairs.
    """
    S = int(size)
    face_id = np.full(S * S, -1, np.int64)
    bary = np.zeros((S * S, 3), np.float32)
    # Texel space: x = u S - 0.5, y = (1 - v) S - 0.5, so texel (i, j) sits at (x, y) = (j, i).
    p = np.stack([uv[:, 0] * S - 0.5, (1.0 - uv[:, 1]) * S - 0.5], 1)
    eps = 1e-7
    for s in range(0, len(faces), chunk):
        fc = faces[s:s + chunk]
        tri = p[fc]  # (n, 3, 2)
        lo = np.clip(np.ceil(tri.min(1) - 1e-9), 0, S - 1).astype(np.int64)  # (n, 2)
        hi = np.clip(np.floor(tri.max(1) + 1e-9), 0, S - 1).astype(np.int64)
        w = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
        h = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
        cnt = w * h
        fidx = np.repeat(np.arange(len(fc)), cnt)  # (K,)
        start = np.cumsum(cnt) - cnt
        k = np.arange(cnt.sum()) - np.repeat(start, cnt)
        x = lo[fidx, 0] + k % w[fidx]
        y = lo[fidx, 1] + k // w[fidx]
        a, b, c = tri[fidx, 0], tri[fidx, 1], tri[fidx, 2]  # (K, 2)
        d = (b[:, 1] - c[:, 1]) * (a[:, 0] - c[:, 0]) + (c[:, 0] - b[:, 0]) * (a[:, 1] - c[:, 1])
        ok = np.abs(d) > 1e-12
        d = np.where(ok, d, 1.0)
        l0 = ((b[:, 1] - c[:, 1]) * (x - c[:, 0]) + (c[:, 0] - b[:, 0]) * (y - c[:, 1])) / d
        l1 = ((c[:, 1] - a[:, 1]) * (x - c[:, 0]) + (a[:, 0] - c[:, 0]) * (y - c[:, 1])) / d
        l2 = 1.0 - l0 - l1
        inside = ok & (l0 >= -eps) & (l1 >= -eps) & (l2 >= -eps)
        t = y[inside] * S + x[inside]
        face_id[t] = fidx[inside] + s
        bary[t] = np.stack([l0[inside], l1[inside], l2[inside]], 1)
    return face_id.reshape(S, S), bary.reshape(S, S, 3)


def rasterize_uv_conservative(uv: np.ndarray, faces: np.ndarray, size: int, chunk: int = RASTER_CHUNK
                              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rasterize_uv`, but every texel whose square a face touches gets a sample: the
    point of the nearest face closest to the texel's centre (inside a face: the centre itself).

    Why: when the atlas is queried on a coarser grid than it is stored at (``bake_albedo``'s
    query grid), a chart narrower than a query texel covers no texel centre, so dilation filled
    it from the next chart over (a dark dot of hair on a jaw, where a sliver of face chart lay
    beside the gutter). Here each chart colours the texels it touches, from its own surface.
    Returns (face (S, S) int64, -1 = none; bary (S, S, 3) float32, of the sample point).

    Two passes: the texels whose centre lies in a face are :func:`rasterize_uv`'s; only the
    rest (the ring around each chart) is searched for the nearest face within half a texel
    diagonal. On the README photo's 10k-face atlas at 1024² that is 0.9 s instead of 3.0 s for
    one pass over every (face, texel) pair of the grown boxes, with the same texels covered.
    """
    S = int(size)
    face0, bary0 = rasterize_uv(uv, faces, S, chunk)
    face_id, bary = face0.reshape(-1), bary0.reshape(-1, 3)
    free = face_id < 0  # texels no face centre-covers: the ones the ring pass may fill
    best = np.full(S * S, np.inf)
    p = np.stack([uv[:, 0] * S - 0.5, (1.0 - uv[:, 1]) * S - 0.5], 1)
    reach = 0.5 * np.sqrt(2.0)  # a texel square touches a face within its half-diagonal
    for s in range(0, len(faces), chunk):
        fc = faces[s:s + chunk]
        tri = p[fc]  # (n, 3, 2)
        lo = np.clip(np.ceil(tri.min(1) - reach), 0, S - 1).astype(np.int64)
        hi = np.clip(np.floor(tri.max(1) + reach), 0, S - 1).astype(np.int64)
        w = np.maximum(hi[:, 0] - lo[:, 0] + 1, 0)
        h = np.maximum(hi[:, 1] - lo[:, 1] + 1, 0)
        cnt = w * h
        fidx = np.repeat(np.arange(len(fc)), cnt)
        k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        wf = w[fidx]
        qx, qy = lo[fidx, 0] + k % wf, lo[fidx, 1] + k // wf
        tex = qy * S + qx
        keep = free[tex]
        fidx, tex = fidx[keep], tex[keep]
        if len(tex) == 0:
            continue
        q = np.stack([qx[keep], qy[keep]], 1).astype(np.float64)  # (K, 2)
        to = tri[fidx]  # (K, 3, 2)
        # the texel centre is outside every face here: the nearest point of the nearest edge
        dists, ts = [], []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            e = to[:, j] - to[:, i]
            t = np.clip(((q - to[:, i]) * e).sum(1) / np.maximum((e * e).sum(1), 1e-18), 0.0, 1.0)
            dists.append(np.linalg.norm(to[:, i] + t[:, None] * e - q, axis=1))
            ts.append(t)
        dists, ts = np.stack(dists, 1), np.stack(ts, 1)  # (K, 3)
        pick = dists.argmin(1)
        rows = np.arange(len(q))
        dk, tk = dists[rows, pick], ts[rows, pick]
        lam = np.zeros((len(q), 3))
        lam[rows, pick] = 1.0 - tk
        lam[rows, (pick + 1) % 3] = tk
        ok = dk <= reach
        tex, dk, fk, lk = tex[ok], dk[ok], fidx[ok] + s, lam[ok]
        order = np.argsort(-dk, kind="stable")  # nearest last: it wins the assignment
        tex, dk, fk, lk = tex[order], dk[order], fk[order], lk[order]
        better = dk < best[tex]
        tex, dk, fk, lk = tex[better], dk[better], fk[better], lk[better]
        best[tex] = dk  # duplicates: the last (nearest) write wins for all three arrays
        face_id[tex] = fk
        bary[tex] = lk
    return face_id.reshape(S, S), bary.reshape(S, S, 3)


def dilate(texture: np.ndarray, covered: np.ndarray, passes: int = 16) -> np.ndarray:
    """Grow chart colours outward across the gutters so bilinear/mip sampling at seams never
    reads background. texture (S, S, C) float, covered (S, S) bool -> (S, S, C).

    Every uncovered texel within ``passes`` texels of a chart takes the colour of the nearest
    covered texel (one distance transform: at 2048^2 0.07 s of CPU where 16 passes of
    neighbour averaging took 1.9 s); the rest of the atlas gets the mean chart colour (it is
    never sampled).
    """
    import cv2

    tex = texture.astype(np.float32).copy()
    if covered.all() or not covered.any():
        return tex
    dist, label = cv2.distanceTransformWithLabels((~covered).astype(np.uint8), cv2.DIST_L2, 3,
                                                  labelType=cv2.DIST_LABEL_PIXEL)
    src = np.flatnonzero(covered)  # label k (1-based) = the k-th covered texel in raster order
    grow = ~covered & (dist <= passes)
    flat = tex.reshape(-1, tex.shape[-1])
    flat[np.flatnonzero(grow)] = flat[src[label[grow] - 1]]
    rest = ~covered & ~grow
    if rest.any():
        tex[rest] = tex[covered].mean(0)
    return tex
