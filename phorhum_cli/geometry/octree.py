"""Coarse-to-fine ("octree") evaluation of an SDF and marching cubes (paper §4, suppl.).

1. Probe the whole reconstruction volume on a coarse grid to find the surface's bounding box.
2. Lay the final grid (``resolution`` cells along the box's longest side) over that box and
   evaluate it level by level: at each level only the cells whose corners straddle the zero
   level set, or whose smallest |sdf| is within ``refine_band`` cell diagonals, are split into 8;
   every other grid point takes the trilinear interpolation of the coarser level (the sign
   there is certain, so marching cubes emits nothing from it).
3. At the finest level the band is narrower (:data:`FINAL_BAND`) and the surface is followed
   instead: every finest cell that shares a face crossed by the zero level with an exact cell
   is evaluated too, until no exact cell has such a face left (:func:`_follow_surface`). Each
   connected piece of the surface that the coarse levels found is then complete: all corners
   of all its cells are exact, whatever the field's Lipschitz constant, and the finest level
   no longer pays for a Lipschitz margin around it (it was most of the queries).
4. Marching cubes at level 0 (scikit-image) on the final grid.

Every cell that contains surface at the finest level has all 8 corners evaluated exactly, so
the mesh equals the dense-grid mesh for every piece of surface the coarser levels see (tests
assert this on analytic shapes and on the shipped network).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from .. import camera
from ..config import MeshConfig

log = logging.getLogger(__name__)

FINAL_BAND = 0.0
"""``band`` of the last refinement (cells of twice the final voxel): 0, only the cells whose
corners straddle zero. Surface following completes every piece of surface from there, so a band
would only catch pieces detached from all others and thinner than two voxels where they cross,
floaters that ``pipeline.drop_floaters`` removes. 0.25 until 2026-12-18: on 9 photos and
generated pictures the meshes were the same bit for bit at 0.25 and 0 (with ``refine_band``
0.25; 43-56 % fewer queries than both bands as before, README "Mesh extraction")."""

_CORNERS = np.stack(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij"), -1).reshape(8, 3)
"""(8, 3) corner offsets of a cell; corner k = (i, j, l) is bit pattern 4 i + 2 j + l."""
_FACES = [(a, side, np.flatnonzero(_CORNERS[:, a] == side)) for a in range(3) for side in (0, 1)]
"""(axis, side, the 4 corners on that face) for the 6 faces of a cell."""

SdfFn = Callable[[np.ndarray], np.ndarray]
"""Batch SDF: points (N, 3) float32 -> distances (N,) float32."""
ProgressFn = Callable[[str, int, int], None]


@dataclass
class OctreeStats:
    """How much work the extraction did."""

    queries: int
    """Number of SDF evaluations (all levels, the coarse probe included)."""
    dense_queries: int
    """Points a dense grid of the same resolution over the same box would evaluate."""
    levels: int
    bounds: np.ndarray
    """(2, 3) box the final grid covers."""
    prior_queries: int = 0
    """Evaluations of the prior's distance (cell centres tested; not SDF queries)."""

    @property
    def fraction(self) -> float:
        return self.queries / max(self.dense_queries, 1)


@dataclass
class Mesh:
    """A triangle mesh: vertices (V, 3) float32, faces (F, 3) int64, vertex normals from MC."""

    vertices: np.ndarray
    faces: np.ndarray
    stats: OctreeStats


def _eval_batched(sdf: SdfFn, pts: np.ndarray, batch: int) -> np.ndarray:
    out = np.empty(len(pts), dtype=np.float32)
    for i in range(0, len(pts), batch):
        out[i:i + batch] = sdf(pts[i:i + batch].astype(np.float32))
    return out


def _grid_points(lo: np.ndarray, step: float, idx: np.ndarray) -> np.ndarray:
    """Integer grid indices (N, 3) -> world points (N, 3)."""
    return lo[None, :] + idx.astype(np.float64) * step


def _cells_to_refine(values: np.ndarray, cell: float, band: float) -> np.ndarray:
    """values (n+1, n+1, n+1) on a level grid -> bool (n, n, n): cells near the surface."""
    corners = np.stack([values[i:values.shape[0] - 1 + i, j:values.shape[1] - 1 + j, k:values.shape[2] - 1 + k]
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])  # (8, n, n, n)
    vmin, vmax = corners.min(0), corners.max(0)
    straddle = (vmin <= 0) & (vmax >= 0)
    near = np.abs(corners).min(0) < band * cell * np.sqrt(3.0)
    return straddle | near


def _follow_surface(sdf: SdfFn, values: np.ndarray, known: np.ndarray, seeds: np.ndarray,
                    origin: np.ndarray, voxel: float, batch: int) -> int:
    """Make every cell of the surface pieces through ``seeds`` exact, in place.

    values, known (X+1, Y+1, Z+1) the finest grid and which of its points are exact; seeds
    (K, 3) cells whose 8 corners are exact. Repeatedly, every cell across a face of a done cell
    on which the 4 corner values straddle 0 gets its corners evaluated. Marching cubes puts
    surface on a face exactly when its corners straddle 0, so the done cells end up closed
    under "the surface continues into the next cell". Returns the number of SDF queries.
    """
    cells = np.array(values.shape) - 1
    done = np.zeros(tuple(cells), dtype=bool)
    front = seeds
    done[front[:, 0], front[:, 1], front[:, 2]] = True
    queries = 0
    while len(front):
        c = front[:, None, :] + _CORNERS[None]  # (K, 8, 3)
        v = values[c[..., 0], c[..., 1], c[..., 2]]  # (K, 8) exact
        nxt = []
        for axis, side, corners in _FACES:
            f = v[:, corners]
            cross = (f.min(1) <= 0) & (f.max(1) >= 0)
            n = front[cross].copy()
            n[:, axis] += 1 if side else -1
            ok = (n[:, axis] >= 0) & (n[:, axis] < cells[axis])
            nxt.append(n[ok])
        n = np.concatenate(nxt)
        n = n[~done[n[:, 0], n[:, 1], n[:, 2]]]
        if not len(n):
            break
        lin = np.unique(np.ravel_multi_index(n.T, tuple(cells)))
        front = np.stack(np.unravel_index(lin, tuple(cells)), 1)  # (K', 3) new cells
        done[front[:, 0], front[:, 1], front[:, 2]] = True
        pts = (front[:, None, :] + _CORNERS[None]).reshape(-1, 3)
        lin = np.unique(np.ravel_multi_index(pts.T, values.shape))
        lin = lin[~known.ravel()[lin]]
        if len(lin):
            todo = np.stack(np.unravel_index(lin, values.shape), 1)
            values[todo[:, 0], todo[:, 1], todo[:, 2]] = _eval_batched(sdf, _grid_points(origin, voxel, todo), batch)
            known[todo[:, 0], todo[:, 1], todo[:, 2]] = True
            queries += len(lin)
    return queries


@dataclass(frozen=True)
class Prior:
    """What is known about the SDF before querying it: -reach <= sdf(x) - distance(x) <= reach_in
    everywhere, with ``distance`` 1-Lipschitz (the body prior: the fitted body's signed distance
    and the bounds of f's residual, ``body_residual`` where it grows the body and ``body_carve``
    where it carves into it). A cell whose centre lies farther than reach plus half its diagonal
    outside, or farther than reach_in plus half its diagonal inside, holds no surface (the sign
    of the SDF is that of ``distance`` all over it) and is never refined, whatever the learned
    field does there."""

    distance: SdfFn
    """points (N, 3) float32 -> (N,) float32, 1-Lipschitz."""
    reach: float
    """Bound (m) of distance - sdf: how far outside ``distance``'s surface the SDF's may lie."""
    reach_in: float | None = None
    """Bound (m) of sdf - distance: how far inside it (None: ``reach``)."""
    hull: SdfFn | None = None
    """A second bound, sdf(x) >= hull(x) everywhere, with ``hull`` 1-Lipschitz (the silhouette's
    cone, :mod:`phorhum_cli.geometry.silhouette`): a cell farther than half its diagonal outside
    it holds no surface either, and a cell counts as certainly inside only if it also lies that
    far inside it."""
    blend: float = 0.0
    """The SDF is a smooth maximum of the field and ``hull`` that may exceed the plain maximum by
    up to blend / 4 (:func:`phorhum_cli.geometry.silhouette.smooth_max`): certainly-inside cells
    must lie that much deeper."""


def _drop_certain(refine: np.ndarray, lo: np.ndarray, step: np.ndarray, prior: Prior | None) -> int:
    """Clear, in place, the cells of ``refine`` (n, n, n) bool (cell (i, j, k) spans lo + (i, j, k)
    * step, step (3,)) that ``prior`` proves empty. Returns the distance queries spent."""
    if prior is None or not refine.any():
        return 0
    ci = np.argwhere(refine)  # (M, 3)
    d = prior.distance((lo + (ci + 0.5) * step).astype(np.float32))  # (M,) at the centres
    half = 0.5 * float(np.linalg.norm(step))
    reach_in = prior.reach if prior.reach_in is None else prior.reach_in
    extra = 0.25 * prior.blend if prior.hull is not None else 0.0
    outside, inside = d > prior.reach + half, d < -(reach_in + half + extra)
    if prior.hull is not None:
        # 1.1: the cone's lateral distance grows with depth too, a few per cent steeper than 1
        h = prior.hull((lo + (ci + 0.5) * step).astype(np.float32))
        outside |= h > 1.1 * half
        inside &= h < -(1.1 * half + extra)
    empty = outside | inside
    refine[tuple(ci[empty].T)] = False
    return len(ci)


def find_bounds(sdf: SdfFn, cfg: MeshConfig, bounds: np.ndarray | None = None,
                prior: Prior | None = None) -> tuple[np.ndarray, int]:
    """Probe the volume at cfg.coarse_resolution and return the surface's (2, 3) bounding box
    (with margin, clipped to the volume) and the number of queries spent."""
    vol = camera.box_bounds() if bounds is None else np.asarray(bounds, dtype=np.float64)
    n = cfg.coarse_resolution
    axes = [np.linspace(vol[0, a], vol[1, a], n + 1) for a in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    cell = (vol[1] - vol[0]).max() / n
    step = (vol[1] - vol[0]) / n
    if prior is None:
        v = _eval_batched(sdf, g, cfg.batch_points).reshape(n + 1, n + 1, n + 1)
        queries = g.shape[0]
    else:
        # A cell the prior proves empty is dropped below whatever its corners hold, so only the
        # corners of the other cells are queried (the rest stay NaN, which no test below
        # passes): the same box for a fraction of the probe (the body and its reach fill little
        # of the volume).
        open_cells = np.ones((n, n, n), dtype=bool)
        _drop_certain(open_cells, vol[0], step, prior)
        need = np.zeros((n + 1,) * 3, dtype=bool)
        for i, j, k in _CORNERS:
            need[i:n + i, j:n + j, k:n + k] |= open_cells
        v = np.full((n + 1,) * 3, np.nan, dtype=np.float32)
        if need.any():
            v[need] = _eval_batched(sdf, g[need.ravel()], cfg.batch_points)
        queries = int(need.sum())
    with np.errstate(invalid="ignore"):
        near = _cells_to_refine(v, cell, cfg.band)
    _drop_certain(near, vol[0], step, prior)
    if not near.any():
        return vol.copy(), queries
    idx = np.argwhere(near)
    lo = vol[0] + idx.min(0) * step - cfg.bbox_margin
    hi = vol[0] + (idx.max(0) + 1) * step + cfg.bbox_margin
    return np.stack([np.maximum(lo, vol[0]), np.minimum(hi, vol[1])]), queries


def evaluate_octree(sdf: SdfFn, cfg: MeshConfig, bounds: np.ndarray | None = None,
                    progress: ProgressFn | None = None, prior: Prior | None = None
                    ) -> tuple[np.ndarray, np.ndarray, float, OctreeStats]:
    """Evaluate the SDF on the final grid, coarse to fine; ``prior`` skips cells it proves empty.

    Returns (values (R+1, R+1, R+1) float32, origin (3,), voxel size, stats) where R is
    cfg.resolution rounded so that voxels are cubes covering the surface's bounding box.
    """
    box, probe_queries = find_bounds(sdf, cfg, bounds, prior)
    R = cfg.resolution
    voxel = float((box[1] - box[0]).max() / R)
    dims = np.minimum(np.ceil((box[1] - box[0]) / voxel).astype(int), R)  # cells per axis
    # Level grids: the finest has `dims` cells; coarser levels halve it. Pad the finest grid up
    # to a multiple of 2^levels so every level nests exactly.
    levels = int(np.log2(R // cfg.coarse_resolution)) if R > cfg.coarse_resolution else 0
    mult = 2 ** levels
    dims_p = ((dims + mult - 1) // mult) * mult
    centre = (box[0] + box[1]) / 2.0
    origin = centre - dims_p * voxel / 2.0

    # Level 0 (coarsest): evaluate everything.
    n0 = dims_p // mult
    step0 = voxel * mult
    idx = np.stack(np.meshgrid(*[np.arange(d + 1) for d in n0], indexing="ij"), -1).reshape(-1, 3)
    values = _eval_batched(sdf, _grid_points(origin, step0, idx), cfg.batch_points).reshape(*(n0 + 1))
    queries = probe_queries + idx.shape[0]
    if progress:
        progress("octree", 1, levels + 1)
    known = np.ones(values.shape, dtype=bool)  # grid points whose value is exact
    prior_queries = 0
    offs = np.stack(np.meshgrid([0, 1, 2], [0, 1, 2], [0, 1, 2], indexing="ij"), -1).reshape(-1, 3)
    for lvl in range(1, levels + 1):
        coarse_cell = voxel * 2 ** (levels - lvl + 1)
        final = lvl == levels
        refine = _cells_to_refine(values, coarse_cell, FINAL_BAND if final else cfg.refine_band)  # (n, n, n) coarse cells
        prior_queries += _drop_certain(refine, origin, np.full(3, coarse_cell), prior)
        n = np.array(values.shape) - 1
        # Upsample the coarse level trilinearly onto the next grid (2n + 1 points per axis).
        t = torch.from_numpy(values)[None, None]
        fine = F.interpolate(t, size=tuple(int(2 * k + 1) for k in n), mode="trilinear",
                             align_corners=True)[0, 0].numpy()
        known_fine = np.zeros(fine.shape, dtype=bool)
        known_fine[::2, ::2, ::2] = known
        ci = np.argwhere(refine)  # (M, 3)
        if len(ci):
            # All 27 grid points of every refined coarse cell become exact.
            need = np.zeros(fine.shape, dtype=bool)
            pts = (2 * ci[:, None, :] + offs[None]).reshape(-1, 3)  # (27 M, 3)
            need[pts[:, 0], pts[:, 1], pts[:, 2]] = True
            todo = np.argwhere(need & ~known_fine)
            if len(todo):
                step = voxel * 2 ** (levels - lvl)
                fine[todo[:, 0], todo[:, 1], todo[:, 2]] = _eval_batched(
                    sdf, _grid_points(origin, step, todo), cfg.batch_points)
                queries += len(todo)
            known_fine |= need
        if final and len(ci):
            seeds = (2 * ci[:, None, :] + _CORNERS[None]).reshape(-1, 3)  # the refined cells' 8 children
            queries += _follow_surface(sdf, fine, known_fine, seeds, origin, voxel, cfg.batch_points)
        values, known = fine, known_fine
        if progress:
            progress("octree", lvl + 1, levels + 1)
    dense = int(np.prod(dims_p + 1))
    stats = OctreeStats(queries=int(queries), dense_queries=dense, levels=levels + 1,
                        bounds=np.stack([origin, origin + dims_p * voxel]), prior_queries=prior_queries)
    return values.astype(np.float32), origin, voxel, stats


def extract_mesh(sdf: SdfFn, cfg: MeshConfig = MeshConfig(), bounds: np.ndarray | None = None,
                 progress: ProgressFn | None = None, prior: Prior | None = None) -> Mesh:
    """SDF -> triangle mesh at level 0 via the octree and scikit-image's marching cubes.

    ``prior``: a bound on the SDF (:class:`Prior`) that spares the queries of cells it proves
    empty. Returns an empty mesh (0 vertices) when the SDF has no zero crossing in the volume.
    """
    from skimage.measure import marching_cubes

    values, origin, voxel, stats = evaluate_octree(sdf, cfg, bounds, progress, prior)
    if not (values.min() < 0 < values.max()):
        return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64), stats)
    verts, faces, _normals, _ = marching_cubes(values, level=0.0, spacing=(voxel,) * 3)
    verts = (verts + origin[None]).astype(np.float32)
    # skimage's default (gradient_direction="descent") already winds faces counter-clockwise
    # seen from outside for an SDF that is positive outside; the sphere test checks it.
    faces = faces.astype(np.int64)
    return Mesh(verts, np.ascontiguousarray(faces), stats)


def dense_grid(sdf: SdfFn, bounds: np.ndarray, resolution: int, batch: int = 64 ** 3) -> tuple[np.ndarray, float]:
    """Reference: evaluate the SDF on every point of a dense grid (tests, benchmarks)."""
    voxel = float((bounds[1] - bounds[0]).max() / resolution)
    dims = np.round((bounds[1] - bounds[0]) / voxel).astype(int)
    axes = [bounds[0, a] + np.arange(dims[a] + 1) * voxel for a in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return _eval_batched(sdf, g, batch).reshape(*(dims + 1)), voxel
