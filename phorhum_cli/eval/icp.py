"""Similarity ICP: align a reconstruction to its ground truth before the 3D metrics (paper §4.1).

A single image fixes a person's shape only up to scale and depth, so the paper aligns each
reconstruction with ICP first. We fit a similarity (rotation, translation, uniform scale) by
Umeyama's closed form on every iteration, with nearest-neighbour correspondences from a KD-tree
and trimming of the worst pairs (robust to parts the other mesh lacks).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)


@dataclass
class Similarity:
    """x -> scale * rotation @ x + translation."""

    rotation: np.ndarray
    """(3, 3) float, a proper rotation."""
    translation: np.ndarray
    """(3,) float."""
    scale: float

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N, 3)."""
        return self.scale * points @ self.rotation.T + self.translation

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m

    def compose(self, first: "Similarity") -> "Similarity":
        """self after first."""
        return Similarity(self.rotation @ first.rotation,
                          self.scale * first.translation @ self.rotation.T + self.translation,
                          self.scale * first.scale)

    @staticmethod
    def identity() -> "Similarity":
        return Similarity(np.eye(3), np.zeros(3), 1.0)


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity mapping src (N, 3) onto dst (N, 3) (Umeyama 1991)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)  # (3, 3)
    u, sig, vt = np.linalg.svd(cov)
    s = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[-1] = -1.0  # reflection -> proper rotation
    rot = u @ np.diag(s) @ vt
    var_s = float((xs ** 2).sum() / len(src))
    scale = float((sig * s).sum() / var_s) if with_scale and var_s > 0 else 1.0
    return Similarity(rot, mu_d - scale * rot @ mu_s, scale)


def icp_similarity(src: np.ndarray, dst: np.ndarray, iterations: int = 50, trim: float = 0.9,
                   with_scale: bool = True, init_centroid: bool = True, tol: float = 1e-5) -> Similarity:
    """Similarity that aligns point set src (N, 3) onto dst (M, 3).

    iterations : maximum ICP iterations;
    trim : share of correspondences (closest first) kept in each Umeyama fit;
    with_scale : also fit a uniform scale (False: rigid ICP);
    init_centroid : start by moving src's centroid onto dst's (and, with scale, matching the
        RMS spread), which removes most of the depth/scale ambiguity before the first match;
    tol : stop when the mean trimmed squared residual changes by less than this (relative).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    tree = cKDTree(dst)
    total = Similarity.identity()
    if init_centroid:
        scale = 1.0
        if with_scale:
            rs = np.sqrt(((src - src.mean(0)) ** 2).sum(1).mean())
            rd = np.sqrt(((dst - dst.mean(0)) ** 2).sum(1).mean())
            scale = float(rd / rs) if rs > 0 else 1.0
        total = Similarity(np.eye(3), dst.mean(0) - scale * src.mean(0), scale)
    cur = total.apply(src)
    # Correspondences in both directions (src -> nearest dst and dst -> nearest src): with
    # one-directional matches a scaled fit is biased towards shrinking src onto the densest
    # part of dst (seen here: scale 0.55 on reconstructions that matched at 1.0).
    keep_s = max(3, int(round(trim * len(src))))
    keep_d = max(3, int(round(trim * len(dst))))
    prev = np.inf
    for it in range(iterations):
        d, idx = tree.query(cur, k=1, workers=-1)
        d2, idx2 = cKDTree(cur).query(dst, k=1, workers=-1)
        o1 = np.argsort(d)[:keep_s]
        o2 = np.argsort(d2)[:keep_d]
        a = np.concatenate([cur[o1], cur[idx2[o2]]])
        b = np.concatenate([dst[idx[o1]], dst[o2]])
        step = umeyama(a, b, with_scale=with_scale)
        total = step.compose(total)
        cur = total.apply(src)
        err = float(0.5 * (np.mean(d[o1] ** 2) + np.mean(d2[o2] ** 2)))
        if np.isfinite(prev) and abs(prev - err) <= tol * max(prev, 1e-12):
            break
        prev = err
    log.debug("icp: %d iterations, scale %.4f, residual %.3e", it + 1, total.scale, prev)
    return total
