"""Refit the body's pose to the reconstructed surface before rigging.

The photo fit sees keypoints and a silhouette only, so its limbs can bend in depth where the
person's do not (on the README photo it bends both knees ~40 degrees under straight legs).
Rigging with that pose would bend the straight reconstructed legs when the avatar is
straightened. Here the fitted bones turn (shape and placement stay) so that the body lies in
the reconstructed surface: a symmetric nearest-point distance between the body and the mesh,
correspondences renewed every few steps (matched in position and normal), plus a pull toward
the photo fit.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace

import numpy as np
import torch

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefineConfig:
    """Pose refinement against the reconstruction."""

    steps: int = 120
    """Adam steps at most (0: keep the photo fit's pose)."""
    tol: float = 0.005
    """Stop at a renewal of the correspondences once the loss changed by less than this fraction
    over the last ``rematch_every`` steps (0: always run ``steps``). On the README photo the
    loss is flat from step ~70 (0.00337 at 60, 0.00336 at 70, 0.00335 from 80 to 120): the
    refit stops at 70 of 120 steps, ~2 s sooner: mesh-to-body 34.56 mm instead of 34.33 (from
    43.87 before the refit), the largest bone turned 19.5 instead of 21.3 degrees."""
    lr: float = 0.03
    """Adam learning rate (rotation vectors, radians)."""
    rematch_every: int = 10
    """Steps between renewals of the nearest-point correspondences."""
    max_distance: float = 0.12
    """Pairs farther apart than this (m) are ignored (hands, hair, loose hems)."""
    prior: float = 0.0005
    """Weight of the squared distance (rad^2) of each bone's rotation from the photo fit's."""
    samples: int = 4000
    """Mesh vertices sampled per correspondence set."""
    body_samples: int = 4000
    """Body vertices the distance is measured at (0: all 13,718): the loss skins only these; the
    body's normals for matching come from a full no-grad pose at each renewal."""

    def __post_init__(self) -> None:
        if self.steps < 0 or self.rematch_every < 1 or self.samples < 10 or not 0 <= self.tol < 1:
            raise ValueError("steps must be >= 0, rematch_every >= 1, samples >= 10 and 0 <= tol < 1")
        if not (self.lr > 0 and self.max_distance > 0 and self.prior >= 0):
            raise ValueError("lr and max_distance must be > 0 and prior >= 0")


def refine_pose(body, params, vertices: np.ndarray, faces: np.ndarray, scale: float,
                cfg: RefineConfig = RefineConfig()):
    """The body ``params`` with its fitted bones turned to lie in a mesh: -> (BodyParams, stats).

    vertices (V, 3) / faces (F, 3): the reconstruction in the camera frame, in which the body
    sits scaled by ``scale`` (the result's depth normalisation)."""
    from scipy.spatial import cKDTree

    from phorhum_cli.body.adam import Adam
    from phorhum_cli.body.deps import import_roma

    roma = import_roma()

    from .skin import vertex_normals

    t0 = time.perf_counter()
    names = list(params.bone_rotvecs)
    if cfg.steps == 0 or not names:
        return params, {"refine_steps": 0}
    mesh_v = np.asarray(vertices, np.float64)
    mesh_n = vertex_normals(mesh_v, faces)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(mesh_v), min(cfg.samples, len(mesh_v)), replace=False)
    mv, mn = mesh_v[pick], mesh_n[pick]
    mesh_tree = cKDTree(np.concatenate([mv, 0.05 * mn], 1))
    mv_t = torch.tensor(mv, dtype=torch.float32)
    ids = [body.bone_index[n] for n in names]
    rv0 = torch.tensor([params.bone_rotvecs[n] for n in names], dtype=torch.float32)  # (K, 3)
    rv = rv0.clone().requires_grad_(True)
    ph = body.phenotype_tensor(params.phenotype)
    R = torch.as_tensor(np.asarray(params.rotation), dtype=torch.float32)[None]
    t = torch.as_tensor(np.asarray(params.translation), dtype=torch.float32)[None]
    opt = Adam([rv], lr=cfg.lr)
    with torch.no_grad():
        rest = body.rest(ph)  # shape is fixed here: Anny's blendshapes once, not per step
    n_body = body.n_vertices
    sub = (torch.from_numpy(np.sort(rng.choice(n_body, cfg.body_samples, replace=False)))
           if 0 < cfg.body_samples < n_body else None)

    def verts(subset: bool = True) -> torch.Tensor:
        P = torch.eye(4).repeat(1, len(body.bone_labels), 1, 1).clone()  # (1, J, 4, 4)
        P[:, ids, :3, :3] = roma.rotvec_to_rotmat(rv)[None]
        return body.pose_rest(rest, P, R, t, vertex_subset=sub if subset else None,
                              keypoints=False).vertices[0] * scale  # (S or B, 3)

    def dist() -> float:
        with torch.no_grad():
            bv = verts(subset=False).numpy()
        return float(cKDTree(bv).query(mv)[0].mean())

    before = dist()
    pairs = None
    last = None  # the loss at the previous renewal
    done = 0
    for step in range(cfg.steps):
        v = verts()
        renew = pairs is None or step % cfg.rematch_every == 0
        if renew:
            with torch.no_grad():
                full = verts(subset=False).numpy().astype(np.float64)
            bn = vertex_normals(full, body.faces)
            bv = full if sub is None else full[sub.numpy()]
            bn = bn if sub is None else bn[sub.numpy()]
            feat = np.concatenate([bv, 0.05 * bn], 1)
            d_mb, j_mb = cKDTree(feat).query(np.concatenate([mv, 0.05 * mn], 1))  # mesh -> body
            d_bm, j_bm = mesh_tree.query(feat)  # body -> mesh
            keep_mb = np.linalg.norm(bv[j_mb] - mv, axis=1) < cfg.max_distance
            keep_bm = np.linalg.norm(mv[j_bm] - bv, axis=1) < cfg.max_distance
            pairs = (torch.from_numpy(np.flatnonzero(keep_mb)), torch.from_numpy(j_mb[keep_mb]),
                     torch.from_numpy(np.flatnonzero(keep_bm)), torch.from_numpy(j_bm[keep_bm]))
        i_m, j_b, i_b, j_m = pairs
        e = ((v[j_b] - mv_t[i_m]) ** 2).sum(1).mean() + ((v[i_b] - mv_t[j_m]) ** 2).sum(1).mean()
        loss = e + cfg.prior * ((rv - rv0) ** 2).sum()
        if renew:
            now = float(loss.detach())
            # |change|: the loss can rise for a while (Adam's first steps overshoot a bent knee)
            if cfg.tol > 0 and last is not None and abs(last - now) < cfg.tol * last:
                break
            last = now
        done = step + 1
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = dist()
    out = replace(params, bone_rotvecs={n: [float(x) for x in rv[i].detach()] for i, n in enumerate(names)})
    change = np.degrees(np.linalg.norm((rv.detach() - rv0).numpy(), axis=1))
    stats = {"refine_steps": done, "mesh_to_body_mm_before": round(1000 * before, 2),
             "mesh_to_body_mm_after": round(1000 * after, 2), "largest_bone_change_deg": round(float(change.max()), 1),
             "refine_seconds": round(time.perf_counter() - t0, 3)}
    log.info("refine: %s", stats)
    return out, stats
