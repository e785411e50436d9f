"""Cutting arms fused to the body: a body whose hanging arms are fused to its sides (its own
surface grown 2 cm, as a reconstruction fuses a hoodie's sleeves) re-posed to a T-pose."""
from __future__ import annotations

import numpy as np
import pytest

from phorhum_cli.avatar.cut import CutConfig
from phorhum_cli.avatar.pose import NAMED_POSES, arms
from phorhum_cli.avatar.rig import FLIP, repose, rig_mesh, skinning_matrices
from phorhum_cli.body.model import ANNY_TO_CAMERA, get_body
from phorhum_cli.body.params import BodyParams

HANGING = BodyParams(phenotype={"weight": 0.6}, bone_rotvecs=arms(-0.55), rotation=ANNY_TO_CAMERA,
                     translation=np.array([0.0, 0.0, 2.8]))


@pytest.fixture(scope="module")
def fused():
    """(body, Y-up vertices, faces) of the hanging-arm body's 2 cm offset surface (1 cm grid)."""
    from skimage.measure import marching_cubes

    from phorhum_cli.body.field import BodySDF

    body = get_body("cpu")
    bv = body.mesh(HANGING) @ FLIP
    sdf = BodySDF(bv, body.faces, np.zeros_like(bv), max_dist=0.3)
    h, lo = 0.01, bv.min(0) - 0.05
    axes = [np.arange(lo[i], bv.max(0)[i] + 0.05, h) for i in range(3)]
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    d = sdf.distance(G).reshape([len(a) for a in axes]) - 0.02
    v, f, _, _ = marching_cubes(d, 0.0, spacing=(h, h, h))
    return body, v + lo, f[:, ::-1].astype(np.int64).copy()


def _stretched(av, V, factor=3.0) -> int:
    """Faces of the input surface (caps left out) with an edge ``factor`` x its photo length."""
    F = av.faces[(av.cap[av.faces] < 0).all(1)]
    e0 = np.linalg.norm(av.vertices[F] - av.vertices[np.roll(F, 1, 1)], axis=2)
    e1 = np.linalg.norm(V[F] - V[np.roll(F, 1, 1)], axis=2)
    return int(((e1 / np.maximum(e0, 1e-4)) > factor).any(1).sum())


def test_cut_frees_fused_arms(fused):
    body, v, f = fused
    plain = rig_mesh(v, f, body, HANGING, 1.0, np.zeros(3), cut=CutConfig(enabled=False))
    cut = rig_mesh(v, f, body, HANGING, 1.0, np.zeros(3))
    st = cut.stats["cut"]
    assert st["cut_edges"] > 100 and st["caps"] >= 4, st  # both sides of both arms closed
    # the photo pose is the input: copies, exact off the cut line; the line's vertices slid
    # along the surface (its saw-tooth straightened: shorter), never off it
    import trimesh

    keep = cut.cap < 0
    moved = np.abs(cut.vertices[keep] - v[cut.source[keep]]).max(1) > 0
    assert 0 < moved.sum() <= st["split_vertices"] * 3, (moved.sum(), st)
    _, dist, _ = trimesh.proximity.closest_point(trimesh.Trimesh(v, f, process=False), cut.vertices[keep][moved])
    assert dist.max() < 1e-6 and st["cut_line_moved_mm"] < 20.0, (dist.max(), st)  # 1 cm grid: 12.2 mm
    assert st["cut_line_length_ratio"] < 0.8, st  # measured 0.54: the staircase of a 1 cm grid
    assert np.abs(skinning_matrices(cut, cut.photo_world, cut.placement) - np.eye(4)).max() < 1e-9
    # with the line left as it is, the copies are the input bit for bit
    raw = rig_mesh(v, f, body, HANGING, 1.0, np.zeros(3), cut=CutConfig(straighten_rounds=0))
    keep = raw.cap < 0
    assert np.abs(raw.vertices[keep] - v[raw.source[keep]]).max() == 0.0
    (vp,), _, _ = repose(plain, [NAMED_POSES["t-pose"]], body)
    (vc,), _, _ = repose(cut, [NAMED_POSES["t-pose"]], body)
    n_plain, n_cut = _stretched(plain, vp), _stretched(cut, vc)
    # measured (57k faces): 8,586 faces stretched over 3x without the cut, 189 with it
    # (a-pose 3,779 / 60, arms-up 10,237 / 344)
    assert n_cut * 10 < n_plain, (n_plain, n_cut)


def test_free_arms_are_not_cut(fused):
    """The body's own surface (arms apart from the sides in its A-pose): nothing to cut."""
    body, _, _ = fused
    params = BodyParams(phenotype={}, bone_rotvecs={}, rotation=ANNY_TO_CAMERA, translation=np.array([0.0, 0.0, 2.8]))
    av = rig_mesh(body.mesh(params) @ FLIP, body.faces, body, params, 1.0, np.zeros(3))
    assert av.stats["cut"]["cut_edges"] == 0 and len(av.vertices) == body.n_vertices


def test_rim_runs_split_a_slit_at_its_side_change():
    """A slit cut along its whole length has no shared vertex: its boundary loop runs down the
    arm's side and back up the torso's; closing it whole would sew the arm back on (a web)."""
    from phorhum_cli.avatar.cut import _rim_runs

    side = np.array([2, 2, 2, 2, 0, 0, 0, 0])
    assert _rim_runs(list(range(8)), side) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    shared = np.array([-1, 2, 2, -1, 0, 0])  # ends kept: both runs end on them
    assert _rim_runs(list(range(6)), shared) == [[0, 1, 2, 3], [3, 4, 5, 0]]
    assert _rim_runs([5, 6, 7], np.array([0, 0, 0, 0, 0, 1, 1, 1])) == [[5, 6, 7]]


def test_cap_patch_is_a_membrane():
    """A planar circular rim gets a planar patch inside it, every face turned like the fan it
    replaces; a saddle-shaped rim a patch within the rim's height range (maximum principle)."""
    from phorhum_cli.avatar.cut import cap_patch

    k = 36
    a = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rim = np.stack([np.cos(a), np.sin(a), np.zeros(k)], 1)
    inner, faces = cap_patch(rim, rings=4)
    assert inner.shape == (3 * k + 1, 3) and faces.shape == (2 * 3 * k + k, 3)
    assert np.abs(inner[:, 2]).max() < 1e-9 and np.linalg.norm(inner[:, :2], axis=1).max() < 1.0
    p = np.concatenate([rim, inner])
    n = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    fan = np.cross(rim[0] - rim[1], -rim[1])  # the fan's face (rim[1], rim[0], centre)
    assert (n @ fan > 0).all()
    rim[:, 2] = 0.1 * np.sin(2 * a)
    inner, _ = cap_patch(rim, rings=4)
    assert np.abs(inner[:, 2]).max() < 0.1 and abs(inner[-1, 2]) < 1e-9


def test_pinch_vertex_comes_apart():
    """Two closed surfaces of different parts that touch at one vertex (no shared edge) do not
    stay joined there: the vertex is split, one copy per part."""
    import trimesh

    from phorhum_cli.avatar.cut import cut_fused_arms

    a = trimesh.creation.uv_sphere(radius=0.1, count=[12, 12])
    b = a.copy()
    b.apply_translation([0, 0, 0.2])
    top = int(np.argmax(a.vertices[:, 2]))
    bottom = int(np.argmin(b.vertices[:, 2]))
    v = np.concatenate([a.vertices, b.vertices])
    fb = np.asarray(b.faces) + len(a.vertices)
    fb[fb == bottom + len(a.vertices)] = top  # b's south pole is a's north pole
    f = np.concatenate([a.faces, fb])
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    v, f = v[used], remap[f]
    labels = np.concatenate([np.zeros(len(a.vertices), np.int64), np.ones(len(b.vertices), np.int64)])[used]
    body_f = np.concatenate([a.faces, np.asarray(b.faces) + len(a.vertices)])
    body_v = np.concatenate([a.vertices, b.vertices])
    body_l = np.concatenate([np.zeros(len(a.vertices), np.int64), np.ones(len(b.vertices), np.int64)])
    c = cut_fused_arms(v, f, np.arange(len(v)), len(v), body_v, body_f, body_l)
    fa, fb2 = c.faces[: len(a.faces)], c.faces[len(a.faces):]
    assert len(np.intersect1d(fa, fb2)) == 0  # no vertex used by both spheres
    assert len(c.vertices) == len(v) + 1 and np.abs(c.vertices[:len(v)] - v).max() == 0.0
