"""Garments and hair as closed surfaces built around a posed body mesh.

Two constructions, both giving closed, outward-oriented triangle meshes:

* :func:`offset_shell` - a region of the body (a vertex mask) lifted off the skin: an outer
  layer displaced along the normals by thickness + looseness (smoothed, so loose cloth bridges
  the body's concavities), an inner layer just under the skin, and a wall along the region's
  boundary (the visible cuff/hem). Tops, sleeves, trousers, shorts, shoes, short hair.
* :func:`loft` - a tube of per-level, per-angle radii around a vertical axis, capped at both
  ends. Skirts and dresses (bridging the legs) and long hair hanging down the back.

Positions are in Anny's body frame (Z up, metres, the subject faces -Y).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def _adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    deg = np.asarray(a.sum(1)).ravel()
    return sp.diags(1.0 / np.maximum(deg, 1)) @ a


def offset_shell(vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray, mask: np.ndarray,
                 offset: np.ndarray, smooth_iters: int = 3, inner: float = 0.004):
    """Return (vertices (n, 3), faces (m, 3), source (n,) body-vertex index) of a closed shell
    over the body faces whose three vertices are in ``mask``.

    vertices, normals : (V, 3) posed body; faces : (F, 3); mask : (V,) bool;
    offset : (V,) metres of the outer layer above the skin (>= 1 mm).
    Returns None when the region has no faces.
    """
    fsel = faces[mask[faces].all(1)]
    if len(fsel) == 0:
        return None
    src, local = np.unique(fsel, return_inverse=True)
    lf = local.reshape(-1, 3)
    n = len(src)
    v, nrm, off = vertices[src], normals[src], offset[src]
    outer = v + nrm * off[:, None]
    if smooth_iters > 0:
        lap = _adjacency(lf, n)
        for _ in range(smooth_iters):
            outer = outer + 0.6 * (lap @ outer - outer)
        # smoothing shrinks convex parts: push back to at least 60 % of the wanted offset
        h = np.einsum("ij,ij->i", outer - v, nrm)
        outer = outer + nrm * np.maximum(0.0, 0.6 * off - h)[:, None]
    inner_v = v - nrm * inner
    # boundary: directed edges whose reverse is not in the patch
    e = np.concatenate([lf[:, [0, 1]], lf[:, [1, 2]], lf[:, [2, 0]]])
    key = e[:, 0] * n + e[:, 1]
    rkey = e[:, 1] * n + e[:, 0]
    b = e[~np.isin(key, rkey)]
    a_, b_ = b[:, 0], b[:, 1]
    walls = np.concatenate([np.stack([b_, a_, a_ + n], 1), np.stack([b_, a_ + n, b_ + n], 1)])
    out_f = np.concatenate([lf, lf[:, ::-1] + n, walls])
    return np.concatenate([outer, inner_v]), out_f.astype(np.int64), np.concatenate([src, src])


def loft(centres: np.ndarray, radii: np.ndarray, angles: np.ndarray, depth_scale: float = 1.0):
    """Return (vertices, faces) of a capped tube through horizontal rings.

    centres : (K, 3) ring centres (z = ring height, top to bottom); radii : (K, A) radius of
    each ring at ``angles`` (A,) radians measured in the XY plane; y radii are multiplied by
    ``depth_scale`` (elliptic sections).
    """
    k, a = radii.shape
    ring = np.stack([np.cos(angles), np.sin(angles) * depth_scale], 1)  # (A, 2)
    v = np.zeros((k, a, 3))
    v[..., :2] = centres[:, None, :2] + radii[..., None] * ring[None]
    v[..., 2] = centres[:, None, 2]
    verts = np.concatenate([v.reshape(-1, 3), centres[:1], centres[-1:]])
    faces = []
    for i in range(k - 1):
        for j in range(a):
            p, q = i * a + j, i * a + (j + 1) % a
            faces += [[p, p + a, q], [q, p + a, q + a]]
    top, bot = k * a, k * a + 1
    for j in range(a):
        faces.append([top, j, (j + 1) % a])
        faces.append([bot, (k - 1) * a + (j + 1) % a, (k - 1) * a + j])
    faces = np.asarray(faces, dtype=np.int64)
    # make the orientation outward whatever the handedness of the angle sweep
    tri = verts[faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    if vol < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def radial_profile(points: np.ndarray, centre: np.ndarray, levels: np.ndarray, angles: np.ndarray,
                   half_height: float) -> np.ndarray:
    """Return (K, A) the largest radius of ``points`` (N, 3) around ``centre`` (x, y) in each
    level slab and angle bin (0 where a bin is empty, then filled from its neighbours)."""
    k, a = len(levels), len(angles)
    d = points[:, :2] - centre[None, :2]
    r = np.linalg.norm(d, axis=1)
    th = np.arctan2(d[:, 1], d[:, 0])
    bins = np.round((th - angles[0]) / (2 * np.pi / a)).astype(int) % a
    out = np.zeros((k, a))
    for i, z in enumerate(levels):
        sel = np.abs(points[:, 2] - z) < half_height
        if sel.any():
            np.maximum.at(out[i], bins[sel], r[sel])
    for _ in range(a):  # fill empty bins from their neighbours
        empty = out <= 0
        if not empty.any():
            break
        nb = np.maximum(np.roll(out, 1, 1), np.roll(out, -1, 1))
        out = np.where(empty, nb, out)
    return out


def smooth_circular(r: np.ndarray, width: int = 2) -> np.ndarray:
    """Return a max-then-mean filtered copy of (K, A) radii along the angle axis."""
    m = r.copy()
    for s in range(1, width + 1):
        m = np.maximum(m, np.maximum(np.roll(r, s, 1), np.roll(r, -s, 1)))
    out = m.copy()
    for s in range(1, width + 1):
        out += np.roll(m, s, 1) + np.roll(m, -s, 1)
    return out / (2 * width + 1)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Return area-weighted unit vertex normals (V, 3) (unreferenced vertices get +Z)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (F, 3), |fn| = 2 area
    out = np.zeros_like(vertices, dtype=np.float64)
    idx = faces.ravel()
    for d in range(3):
        out[:, d] = np.bincount(idx, weights=np.repeat(fn[:, d], 3), minlength=len(vertices))
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.where(norm > 1e-20, out / np.maximum(norm, 1e-20), np.array([0.0, 0.0, 1.0]))
    return out
