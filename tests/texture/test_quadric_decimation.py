"""Quadric decimation before unwrapping: the face count asked for, the shape kept, values carried."""
from __future__ import annotations

import numpy as np
import trimesh

from phorhum_cli import camera
from phorhum_cli.texture.atlas import cluster_decimate, quadric_decimate

C = np.array(camera.BOX_CENTER)


def _sphere(sub=6):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=0.4)
    return s.vertices + C, s.faces


def test_quadric_decimation_keeps_the_shape_better_than_clustering():
    v0, f0 = _sphere()  # 81,920 faces
    val = v0 - C  # a smooth per-vertex value: the outward direction
    v, f, nval = quadric_decimate(v0, f0, 5000, val)
    assert len(f) == 5000
    tm = trimesh.Trimesh(v, f, process=False)
    assert tm.is_watertight and tm.volume > 0  # closed, faces still wound outward
    r = np.linalg.norm(v - C, axis=1)
    assert np.abs(r - 0.4).max() < 0.003
    # how far the input surface lies from the decimated one: less than clustering leaves
    cv, cf, _ = cluster_decimate(v0, f0, 5000)
    err_q = trimesh.proximity.closest_point(tm, v0[::10])[1].mean()
    err_c = trimesh.proximity.closest_point(trimesh.Trimesh(cv, cf, process=False), v0[::10])[1].mean()
    assert err_q < 0.7 * err_c, (err_q, err_c)
    # values come from the nearest input vertex: the outward direction at each new vertex
    cos = (nval * (v - C)).sum(1) / (np.linalg.norm(nval, axis=1) * r)
    assert cos.min() > 0.99


def test_small_meshes_are_returned_as_they_are():
    v0, f0 = _sphere(sub=2)
    v, f, _ = quadric_decimate(v0, f0, 10000)
    assert len(f) == len(f0) and np.array_equal(v, v0)


def test_conservative_raster_gives_slivers_their_own_texels():
    from phorhum_cli.texture.atlas import rasterize_uv, rasterize_uv_conservative

    # a big triangle, and beside it a sliver narrower than a texel that covers no texel centre
    uv = np.array([[0.1, 0.1], [0.6, 0.1], [0.1, 0.6],
                   [0.8, 0.2], [0.8 + 0.2 / 64, 0.2], [0.8, 0.7]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    S = 64
    f0, _ = rasterize_uv(uv, faces, S)
    f1, b1 = rasterize_uv_conservative(uv, faces, S)
    assert (f0 == 1).sum() == 0  # the plain raster misses the sliver
    assert (f1 == 1).sum() >= 20  # ~ its 32 texels of height
    inside = f0 >= 0
    assert np.array_equal(f1[inside], f0[inside])  # texel centres inside a face keep it
    assert (f1 >= 0).sum() > inside.sum()  # and the border texels a face touches are added
    assert b1[f1 >= 0].min() >= -1e-6 and np.allclose(b1[f1 >= 0].sum(-1), 1.0)  # points on the face


def test_dilation_copies_the_nearest_chart_texel_and_fills_the_rest_with_the_mean():
    from phorhum_cli.texture.atlas import dilate

    tex = np.zeros((32, 32, 3), np.float32)
    cov = np.zeros((32, 32), bool)
    tex[4:8, 4:8], cov[4:8, 4:8] = 0.2, True  # two charts
    tex[20:24, 20:24], cov[20:24, 20:24] = 0.8, True
    out = dilate(tex, cov, passes=3)
    assert np.allclose(out[cov], tex[cov])  # charts untouched
    assert np.allclose(out[9, 6], 0.2) and np.allclose(out[18, 21], 0.8)  # gutters: nearest chart
    assert np.allclose(out[0, 31], 0.5)  # beyond 3 texels: the mean chart colour
