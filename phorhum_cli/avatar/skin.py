"""Skinning weights for a reconstructed surface, transferred from the fitted body.

Each surface vertex takes the Anny weights of the body vertex nearest to it in position and
normal (a 6-D search, so the inside of a wide sleeve finds the arm, not the torso's flank it
is closer to) when that vertex is near and faces the same way; the others (a hand pressed to the hip, the far side of a wide sleeve, hair standing off
the head) get weights inpainted from their matched neighbours by a harmonic (Laplace) solve
over the mesh, after "Robust Skin Weights Transfer via Weight Inpainting" (Abdrashitov et al.,
SIGGRAPH Asia 2023). A few rounds of neighbour averaging then smooth the field, so that cloth
between two bones (a hem between the legs, a hood on the shoulders) stretches instead of
tearing, and each vertex keeps its four largest weights (glTF's JOINTS_0 / WEIGHTS_0).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SkinConfig:
    """How weights go from the body to the surface."""

    max_distance: float = 0.10
    """A surface vertex farther than this (m) from the body is not matched; its weights are
    inpainted. Loose clothing and hair lie within a few cm of the fitted body."""
    normal_weight: float = 0.05
    """Metres one unit of normal difference counts as in the nearest-body-vertex search
    (|p - q|^2 + normal_weight^2 |n_p - n_q|^2)."""
    min_normal_dot: float = 0.0
    """Matched only where the surface normal and the body normal agree this well (cosine): a
    vertex on the inside of an arm that touches the torso does not take the torso's weights."""
    smooth_iterations: int = 30
    """Rounds of neighbour averaging after the transfer (0: none)."""
    smooth_step: float = 0.5
    """Each round moves a vertex's weights this fraction toward its neighbours' mean."""
    influences: int = 4
    """Weights kept per vertex (glTF JOINTS_0 holds four)."""

    def __post_init__(self) -> None:
        if not self.max_distance > 0:
            raise ValueError(f"max_distance must be > 0, got {self.max_distance}")
        if self.normal_weight < 0:
            raise ValueError(f"normal_weight must be >= 0, got {self.normal_weight}")
        if not -1.0 <= self.min_normal_dot <= 1.0:
            raise ValueError(f"min_normal_dot must lie in [-1, 1], got {self.min_normal_dot}")
        if self.smooth_iterations < 0 or not 0 < self.smooth_step <= 1:
            raise ValueError("smooth_iterations must be >= 0 and smooth_step in (0, 1]")
        if not 1 <= self.influences <= 8:
            raise ValueError(f"influences must lie in [1, 8], got {self.influences}")


@dataclass
class Transfer:
    """Dense weights of a surface and how they were found."""

    weights: np.ndarray
    """(V, J) float32, rows summing to 1."""
    matched: np.ndarray
    """(V,) bool: took the body's weights directly (the rest were inpainted)."""
    distance: np.ndarray
    """(V,) float: distance to the closest body point (m)."""


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V, 3) float64."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def dense_weights(indices: np.ndarray, weights: np.ndarray, n_bones: int) -> np.ndarray:
    """Sparse per-vertex influences (V, K) indices and weights -> dense (V, n_bones) float32."""
    V = len(indices)
    out = np.zeros((V, n_bones), np.float32)
    np.add.at(out, (np.repeat(np.arange(V), indices.shape[1]), np.asarray(indices).ravel()),
              np.asarray(weights, np.float32).ravel())
    return out


def weld(vertices: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Merge coincident vertices (UV seams split them): -> (unique index per vertex (V,), count U).

    Weights must be computed on the welded mesh, or a seam would get two different weight
    fields and open when the avatar moves."""
    q = np.round(np.asarray(vertices, np.float64) / tol).astype(np.int64)
    _, inv = np.unique(q, axis=0, return_inverse=True)
    inv = inv.ravel()
    return inv, int(inv.max()) + 1


def adjacency(faces: np.ndarray, n: int):
    """Row-normalised vertex adjacency (n, n) scipy CSR of a triangle mesh (uniform weights)."""
    import scipy.sparse as sp

    f = np.asarray(faces)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    A.data[:] = 1.0  # duplicates summed by tocsr: count each edge once
    deg = np.asarray(A.sum(1)).ravel()
    return sp.diags(1.0 / np.maximum(deg, 1)) @ A, deg


def transfer_weights(vertices: np.ndarray, faces: np.ndarray, body_vertices: np.ndarray,
                     body_faces: np.ndarray, body_weights: np.ndarray, cfg: SkinConfig = SkinConfig(),
                     labels: np.ndarray | None = None, body_labels: np.ndarray | None = None) -> Transfer:
    """Weights for a surface from a body in the same frame and pose.

    vertices (V, 3), faces (F, 3): the surface (welded: shared vertices along seams);
    body_vertices (B, 3), body_faces (G, 3), body_weights (B, J) dense -> Transfer.
    ``labels`` (V,) and ``body_labels`` (B,): each vertex searches only the body vertices of
    its own label (the two sides of a cut, avatar.cut, take weights from their own parts).
    """
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from scipy.spatial import cKDTree

    v = np.asarray(vertices, np.float64)
    bv = np.asarray(body_vertices, np.float64)
    bf = np.asarray(body_faces, np.int64)
    n = vertex_normals(v, faces)
    bn = vertex_normals(bv, bf)
    # nearest body vertex in position and normal: the inside of a wide sleeve is nearer the
    # torso's flank than the arm, but faces the other way
    lam = cfg.normal_weight
    bq, q = np.concatenate([bv, lam * bn], 1), np.concatenate([v, lam * n], 1)
    if labels is None or body_labels is None:
        _, near = cKDTree(bq).query(q, k=1)
    else:
        near = np.zeros(len(v), np.int64)
        labels, body_labels = np.asarray(labels), np.asarray(body_labels)
        for g in np.unique(labels):
            sel, bsel = np.flatnonzero(labels == g), np.flatnonzero(body_labels == g)
            if not len(bsel):
                bsel = np.arange(len(bv))
            near[sel] = bsel[cKDTree(bq[bsel]).query(q[sel], k=1)[1]]
    W = np.asarray(body_weights, np.float32)[near].copy()  # (V, J)
    dist = np.linalg.norm(bv[near] - v, axis=1)
    dot = (n * bn[near]).sum(1)
    matched = (dist <= cfg.max_distance) & (dot >= cfg.min_normal_dot)

    A, deg = adjacency(faces, len(v))
    unk = np.flatnonzero(~matched & (deg > 0))
    if len(unk) and matched.any():
        # harmonic inpainting: (I - A) w = 0 on unknown vertices, known ones fixed
        L = sp.eye(len(v), format="csr") - A
        kn = np.flatnonzero(matched)
        L_uu = L[unk][:, unk].tocsc()
        rhs = -(L[unk][:, kn] @ W[kn])  # (U, J)
        # a component of unknowns with no matched neighbour is singular: keep its raw weights
        touch = np.asarray(abs(L[unk][:, kn]).sum(1)).ravel() > 0
        n_comp, lab = sp.csgraph.connected_components(L_uu != 0, directed=False)
        ok_comp = np.zeros(n_comp, bool)
        ok_comp[lab[touch]] = True
        ok = ok_comp[lab]
        if ok.any():
            idx = np.flatnonzero(ok)
            lu = spla.splu(L_uu[idx][:, idx].tocsc())
            cols = np.flatnonzero(np.abs(rhs[idx]).sum(0) > 0)
            sol = lu.solve(np.ascontiguousarray(rhs[idx][:, cols], np.float64))
            Wi = np.zeros((len(idx), W.shape[1]), np.float32)
            Wi[:, cols] = sol
            W[unk[idx]] = Wi
        log.info("skin transfer: %d of %d vertices matched, %d inpainted, %d kept their raw weights",
                 len(kn), len(v), int(ok.sum()), int((~ok).sum()))
    W = np.clip(W, 0, None)
    if cfg.smooth_iterations:
        # only the bones that weigh anything, in float32 (A is float64): 2.5 s -> ~0.6 s for
        # 30 rounds on a 46k-vertex mesh; the result is the same to float32 rounding
        cols = np.flatnonzero(W.any(0))
        Wc = smooth(A, np.ascontiguousarray(W[:, cols]), cfg.smooth_step, cfg.smooth_iterations)
        W.fill(0.0)
        W[:, cols] = Wc
    W /= np.maximum(W.sum(1, keepdims=True), 1e-12)
    return Transfer(weights=W.astype(np.float32, copy=False), matched=matched, distance=dist)


def smooth(A, X: np.ndarray, step: float, iterations: int) -> np.ndarray:
    """``iterations`` rounds of X <- (1 - step) X + step A X, in place: A (n, n) scipy sparse,
    X (n, k) float32 C-contiguous -> X.

    Why not ``X = (1 - step) * X + step * (A @ X)``: every round then allocates and frees three
    (n, k) arrays (~10 MB each for a 43k-vertex mesh). The avatar is rigged on a worker thread,
    whose glibc arena unmaps a heap as soon as it is empty, so in about half the ``reconstruct``
    runs each round faulted its pages in again: 133k page faults, a tenth of the process's
    system time. Here the only buffer is allocated once and A X is accumulated into it by
    scipy's own CSR kernel (``csr_matvecs``, what ``A @ X`` calls; private, so the public
    product is the fallback).
    """
    import scipy.sparse as sp

    A32 = sp.csr_matrix(A, dtype=np.float32)
    X = np.ascontiguousarray(X, np.float32)
    Y = np.empty_like(X)
    try:
        from scipy.sparse._sparsetools import csr_matvecs
    except ImportError:  # pragma: no cover - a scipy that moved its kernels
        csr_matvecs = None
    n, k = X.shape
    for _ in range(iterations):
        if csr_matvecs is not None:
            Y.fill(0.0)
            csr_matvecs(n, n, k, A32.indptr, A32.indices, A32.data, X.ravel(), Y.ravel())
        else:  # pragma: no cover
            Y[...] = A32 @ X
        X *= 1.0 - step
        Y *= step
        X += Y
    return X


def top_influences(weights: np.ndarray, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Dense weights (V, J) -> the k largest per vertex: (indices (V, k) int, weights (V, k)
    float32 summing to 1)."""
    W = np.asarray(weights, np.float32)
    idx = np.argsort(-W, axis=1)[:, :k]
    w = np.take_along_axis(W, idx, 1)
    w = w / np.maximum(w.sum(1, keepdims=True), 1e-12)
    return idx.astype(np.int64), w.astype(np.float32)


def skin(vertices: np.ndarray, indices: np.ndarray, weights: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Linear blend skinning: vertices (V, 3), indices (V, K), weights (V, K), per-bone
    transforms (J, 4, 4) -> (V, 3)."""
    M = np.einsum("vk,vkij->vij", np.asarray(weights, np.float64), np.asarray(transforms, np.float64)[indices])
    return np.einsum("vij,vj->vi", M[:, :3, :3], np.asarray(vertices, np.float64)) + M[:, :3, 3]
