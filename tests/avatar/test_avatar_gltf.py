"""The glTF skin writer and the weight transfer on small synthetic meshes (no Anny)."""
from __future__ import annotations

import numpy as np
import pytest

from phorhum_cli.avatar.gltf import Clip, Skeleton, SkinnedMesh, glb_bytes, node_world, read_skinned_glb, write_glb
from phorhum_cli.avatar.skin import SkinConfig, adjacency, skin, smooth, top_influences, transfer_weights, weld


def cylinder(n_rings=21, n_around=16, length=1.0, radius=0.1):
    """A capped-free tube along +y: vertices (R*A, 3), faces."""
    y = np.linspace(0, length, n_rings)
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    v = np.stack([np.cos(a)[None] * radius + 0 * y[:, None], np.repeat(y[:, None], n_around, 1),
                  np.sin(a)[None] * radius + 0 * y[:, None]], -1).reshape(-1, 3)
    f = []
    for r in range(n_rings - 1):
        for k in range(n_around):
            i, j = r * n_around + k, r * n_around + (k + 1) % n_around
            f += [[i, i + n_around, j], [j, i + n_around, j + n_around]]
    return v, np.array(f)


def two_bone_skeleton():
    local = np.stack([np.eye(4), np.eye(4)])
    local[1, :3, 3] = [0, 0.5, 0]  # the second bone's head halfway up
    world = node_world(local, np.array([-1, 0]))
    return Skeleton(names=["lower", "upper"], parents=np.array([-1, 0]), local=local,
                    inverse_bind=np.linalg.inv(world), armature_translation=np.zeros(3),
                    armature_rotation=np.array([0, 0, 0, 1.0]), armature_scale=1.0), world


def test_glb_round_trip_and_skin(tmp_path):
    pytest.importorskip("pygltflib")
    import pygltflib
    import trimesh

    v, f = cylinder()
    W = np.stack([np.clip(1.5 - 2 * v[:, 1], 0, 1), np.clip(2 * v[:, 1] - 0.5, 0, 1)], 1)
    W /= W.sum(1, keepdims=True)
    idx = np.tile([0, 1, 0, 0], (len(v), 1))
    w = np.concatenate([W, np.zeros((len(v), 2))], 1)
    assert (top_influences(np.concatenate([W, np.zeros((len(v), 3))], 1), 4)[1][:, :2].sum(1) > 0.999).all()
    skel, world = two_bone_skeleton()
    # a clip bending the upper bone 90 degrees about z
    q = np.zeros((3, 2, 4))
    q[..., 3] = 1.0
    q[2, 1] = [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    q[1, 1] = [0, 0, np.sin(np.pi / 8), np.cos(np.pi / 8)]
    clip = Clip("bend", np.array([0, 0.5, 1.0]), q, np.zeros((3, 3)), np.tile([0, 0, 0, 1.0], (3, 1)))
    data = glb_bytes(SkinnedMesh(v, f, idx, w, colors=np.full((len(v), 3), 0.5)), skel, [clip])
    path = write_glb(tmp_path / "tube.glb", data)

    g = pygltflib.GLTF2().load(str(path))
    assert len(g.skins) == 1 and len(g.skins[0].joints) == 2 and g.skins[0].inverseBindMatrices is not None
    prim = g.meshes[0].primitives[0]
    assert prim.attributes.JOINTS_0 is not None and prim.attributes.WEIGHTS_0 is not None
    assert g.accessors[prim.attributes.JOINTS_0].type == "VEC4" and len(g.animations[0].channels) == 3
    m = trimesh.load(path, force="mesh")
    assert len(m.vertices) == len(v) and np.abs(np.asarray(m.vertices) - v).max() < 1e-6

    r = read_skinned_glb(path)
    S = node_world(r["local"], r["parents"])[r["joint_nodes"]] @ r["inverse_bind"]
    assert np.abs(skin(r["vertices"], r["joints"], r["weights"], S) - v).max() < 1e-6  # bind pose = the mesh
    # the last keyframe: the top of the tube (upper bone only) turned 90 degrees about the joint at y = 0.5
    local = r["local"].copy()
    local[3, :3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    S = node_world(local, r["parents"])[r["joint_nodes"]] @ r["inverse_bind"]
    out = skin(r["vertices"], r["joints"], r["weights"], S)
    top = v[:, 1] > 0.99
    assert np.allclose(out[top, 0], -0.5, atol=1e-5) and np.allclose(out[top, 1], 0.5 + v[top, 0], atol=1e-5)


def test_glb_rejects_bad_joints():
    v, f = cylinder(3, 4)
    skel, _ = two_bone_skeleton()
    idx = np.full((len(v), 4), 2)
    with pytest.raises(ValueError, match="joint indices"):
        glb_bytes(SkinnedMesh(v, f, idx, np.full((len(v), 4), 0.25)), skel)


def test_transfer_takes_nearest_weights_and_inpaints():
    """A sleeve (radius 0.15) over a body tube (radius 0.1): weights follow the body's; the
    far cap (0.5 m from the body) is inpainted from its neighbours; seams are welded."""
    bv, bf = cylinder(41, 24)
    bw = np.stack([bv[:, 1] < 0.5, bv[:, 1] >= 0.5], 1).astype(np.float32)
    sv, sf = cylinder(21, 16, radius=0.15)
    sv[sv[:, 1] > 0.99, 0] += 0.5  # the top ring pulled far away
    tr = transfer_weights(sv, sf, bv, bf, bw, SkinConfig(smooth_iterations=0))
    assert (~tr.matched).sum() == 16 and tr.matched[sv[:, 1] < 0.9].all()
    low = sv[:, 1] < 0.4
    assert np.allclose(tr.weights[low, 0], 1.0) and np.allclose(tr.weights[sv[:, 1] > 0.6, 1], 1.0)
    sm = transfer_weights(sv, sf, bv, bf, bw, SkinConfig(smooth_iterations=30))
    mid = np.abs(sv[:, 1] - 0.5) < 0.03
    assert 0.2 < sm.weights[mid, 0].mean() < 0.8  # smoothing blends across the joint
    inv, n = weld(np.concatenate([sv, sv[:5]]))
    assert n == len(sv) and (inv[-5:] == inv[:5]).all()


def test_smoothing_is_the_formula_without_a_buffer_per_round():
    """smooth(): 30 rounds of X <- (1 - s) X + s A X on a 4,000-vertex tube, as the formula
    gives them; its only new array is one buffer, not three per round (numpy's allocations are
    traced by tracemalloc: the formula's peak is about three X above the start)."""
    import tracemalloc

    v, f = cylinder(200, 20)
    A, _ = adjacency(f, len(v))
    rng = np.random.default_rng(0)
    X = rng.random((len(v), 40)).astype(np.float32)
    ref = X.copy()
    A32 = A.astype(np.float32)
    for _ in range(30):
        ref = 0.5 * ref + 0.5 * (A32 @ ref)
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        out = smooth(A, X, 0.5, 30)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert out is X  # in place
    assert np.abs(out - ref).max() < 1e-6
    a32_bytes = A32.data.nbytes + A32.indices.nbytes + A32.indptr.nbytes
    assert peak < X.nbytes * 1.2 + a32_bytes, (peak, X.nbytes)
