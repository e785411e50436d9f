"""Octree extraction equals dense-grid marching cubes on analytic SDFs, at a fraction of the cost."""
import numpy as np
import pytest
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from phorhum_cli import camera
from phorhum_cli.config import MeshConfig
from phorhum_cli.geometry.octree import dense_grid, extract_mesh

C = np.array(camera.BOX_CENTER)


def sphere(p):
    return (np.linalg.norm(p - C, axis=1) - 0.45).astype(np.float32)


def torus(p):
    q = p - C
    r_xz = np.sqrt(q[:, 0] ** 2 + q[:, 2] ** 2) - 0.5
    return (np.sqrt(r_xz ** 2 + q[:, 1] ** 2) - 0.15).astype(np.float32)


def _capsule(p, a, b, r):
    pa, ba = p - a, b - a
    h = np.clip((pa @ ba) / (ba @ ba), 0, 1)
    return np.linalg.norm(pa - h[:, None] * ba, axis=1) - r


def person(p):
    """Union of capsules shaped like a standing person (y down, metres)."""
    c = C
    parts = [
        (c + [0, -0.75, 0], c + [0, -0.72, 0], 0.11),  # head
        (c + [0, -0.55, 0], c + [0, 0.05, 0], 0.17),  # torso
        (c + [-0.2, -0.5, 0], c + [-0.45, 0.0, 0.05], 0.05),  # arms
        (c + [0.2, -0.5, 0], c + [0.45, 0.0, 0.05], 0.05),
        (c + [-0.1, 0.05, 0], c + [-0.15, 0.85, 0], 0.07),  # legs
        (c + [0.1, 0.05, 0], c + [0.15, 0.85, 0], 0.07),
    ]
    return np.min([_capsule(p, np.array(a), np.array(b), r) for a, b, r in parts], axis=0).astype(np.float32)


@pytest.mark.parametrize("sdf,res", [(sphere, 128), (torus, 128), (person, 128), (person, 256)])
def test_octree_equals_dense(sdf, res):
    mesh = extract_mesh(sdf, MeshConfig(resolution=res, coarse_resolution=16))
    vals, vox = dense_grid(sdf, mesh.stats.bounds, res)
    v, f, _, _ = marching_cubes(vals, 0.0, spacing=(vox,) * 3)
    v = v + mesh.stats.bounds[0]
    assert len(mesh.vertices) == len(v)
    assert len(mesh.faces) == len(f)
    d1 = cKDTree(v).query(mesh.vertices)[0].max()
    d2 = cKDTree(mesh.vertices).query(v)[0].max()
    assert max(d1, d2) <= vox
    # a small fraction of the dense grid's points
    limit = {128: 0.25, 256: 0.08}[res]  # 256: 0.122 before surface following
    assert mesh.stats.fraction < limit, mesh.stats.fraction


def test_sphere_radius_and_orientation():
    mesh = extract_mesh(sphere, MeshConfig(resolution=64, coarse_resolution=16))
    r = np.linalg.norm(mesh.vertices - C, axis=1)
    assert abs(r.mean() - 0.45) < 0.005
    import trimesh

    tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
    # outward faces: positive volume, normals point away from the centre
    assert tm.volume > 0
    assert abs(tm.volume - 4 / 3 * np.pi * 0.45 ** 3) / (4 / 3 * np.pi * 0.45 ** 3) < 0.02


def test_empty_volume_gives_empty_mesh():
    mesh = extract_mesh(lambda p: np.ones(len(p), np.float32), MeshConfig(resolution=32, coarse_resolution=8))
    assert len(mesh.vertices) == 0 and len(mesh.faces) == 0


def test_resolution_must_be_power_of_two():
    from phorhum_cli.errors import ConfigError

    with pytest.raises(ConfigError):
        MeshConfig(resolution=200)


def _residual_field(p):
    """A 'body' (a sphere of 0.35 m) with a bounded residual r tanh(f / r), r = 0.2, like the
    body prior: bumps on the surface, and far from it a region where f pulls the field down
    to a few cm (learned fields do this), which a Lipschitz band would refine for nothing."""
    r = 0.2
    q = p - C
    d_body = np.linalg.norm(q, axis=1) - 0.35
    away = 1.0 / (1.0 + np.exp(-(d_body - 0.22) / 0.01)) * (q[:, 2] > 0)  # behind, beyond 22 cm
    f = 0.04 * np.sin(9 * q[:, 0]) * np.cos(7 * q[:, 1]) - 2.0 * away  # there sdf = d_body - 0.2 > 0
    return (d_body + r * np.tanh(f / r)).astype(np.float32), d_body.astype(np.float32)


def test_body_band_prior_spares_queries_and_keeps_the_dense_mesh():
    from phorhum_cli.geometry.octree import Prior

    def body(p):
        return np.clip(_residual_field(p)[1], -0.3, 0.3)

    # the Lipschitz band at every level (refine_band = band), where the prior matters most
    cfg = MeshConfig(resolution=128, coarse_resolution=16, refine_band=1.5)
    plain = extract_mesh(lambda p: _residual_field(p)[0], cfg)
    banded = extract_mesh(lambda p: _residual_field(p)[0], cfg, prior=Prior(body, 0.2))
    for mesh in (plain, banded):
        vals, vox = dense_grid(lambda p: _residual_field(p)[0], mesh.stats.bounds, 128)
        v, f, _, _ = marching_cubes(vals, 0.0, spacing=(vox,) * 3)
        assert len(mesh.vertices) == len(v) and len(mesh.faces) == len(f)
        assert np.abs(mesh.vertices - (v + mesh.stats.bounds[0])).max() < 1e-5
    assert banded.stats.prior_queries > 0
    # 103,389 vs 121,370 queries: the shell behind the body, 2-13 cm from zero, is never refined
    assert banded.stats.queries < 0.9 * plain.stats.queries, (banded.stats.queries, plain.stats.queries)


def _carved_field(p):
    """As :func:`_residual_field`, with the residual bounded asymmetrically like ``body_carve``:
    r = 0.2 where f grows the body, c = 0.04 where it carves, and deep inside (beyond 6 cm) f
    pulls the field up to a few cm below zero, which only the inner bound proves empty."""
    r, c = 0.2, 0.04
    q = p - C
    d_body = np.linalg.norm(q, axis=1) - 0.35
    deep = 1.0 / (1.0 + np.exp((d_body + 0.06) / 0.01))
    f = 0.03 * np.sin(9 * q[:, 0]) * np.cos(7 * q[:, 1]) + 2.0 * deep
    res = np.where(f > 0, c * np.tanh(f / c), r * np.tanh(f / r))
    return (d_body + res).astype(np.float32), d_body.astype(np.float32)


def test_inner_bound_spares_the_inside_and_keeps_the_dense_mesh():
    from phorhum_cli.geometry.octree import Prior

    def body(p):
        return np.clip(_carved_field(p)[1], -0.3, 0.3)

    from phorhum_cli.geometry import octree

    # Lipschitz bands at every level (the defaults before 2026-12-18), where the inner bound is
    # what keeps the deep inside from being refined; the narrow defaults skip it anyway
    cfg = MeshConfig(resolution=128, coarse_resolution=16, refine_band=1.5)
    old = octree.FINAL_BAND
    try:
        octree.FINAL_BAND = 0.25
        sym = extract_mesh(lambda p: _carved_field(p)[0], cfg, prior=Prior(body, 0.2))
        asym = extract_mesh(lambda p: _carved_field(p)[0], cfg, prior=Prior(body, 0.2, 0.04))
    finally:
        octree.FINAL_BAND = old
    for mesh in (sym, asym):
        vals, vox = dense_grid(lambda p: _carved_field(p)[0], mesh.stats.bounds, 128)
        v, f, _, _ = marching_cubes(vals, 0.0, spacing=(vox,) * 3)
        assert len(mesh.vertices) == len(v) and len(mesh.faces) == len(f)
        assert np.abs(mesh.vertices - (v + mesh.stats.bounds[0])).max() < 1e-5
    # 100,082 vs 106,412 queries (108,909 without a prior): the deep inside is never refined
    assert asym.stats.queries < 0.95 * sym.stats.queries, (asym.stats.queries, sym.stats.queries)


def test_surface_following_completes_what_a_narrow_band_misses():
    """With no band at all the coarse levels still find the person, and following the surface
    at the finest level makes every cell of it exact: the dense mesh, at half the queries."""
    from phorhum_cli.geometry import octree

    cfg = MeshConfig(resolution=128, coarse_resolution=16)
    old = octree.FINAL_BAND
    try:
        octree.FINAL_BAND = cfg.band  # the Lipschitz band everywhere: no surface to follow
        wide = extract_mesh(person, cfg)
        octree.FINAL_BAND = 0.0
        narrow = extract_mesh(person, cfg)
    finally:
        octree.FINAL_BAND = old
    assert np.array_equal(wide.faces, narrow.faces)
    assert np.abs(wide.vertices - narrow.vertices).max() == 0.0
    assert narrow.stats.queries < 0.75 * wide.stats.queries


@pytest.mark.parametrize("sdf", [person, torus])
def test_narrow_refine_band_keeps_the_mesh_bit_for_bit(sdf):
    """Between the probe and the last level a narrow band finds the same surface (the last level
    follows it to the end): the same mesh, bit for bit, for a fifth fewer queries or more."""
    wide = extract_mesh(sdf, MeshConfig(resolution=256, coarse_resolution=16, refine_band=1.5))
    narrow = extract_mesh(sdf, MeshConfig(resolution=256, coarse_resolution=16))
    assert MeshConfig().refine_band == 0.25
    assert np.array_equal(wide.faces, narrow.faces)
    assert np.abs(wide.vertices - narrow.vertices).max() == 0.0
    assert narrow.stats.queries < 0.85 * wide.stats.queries, (narrow.stats.queries, wide.stats.queries)


def test_probe_skips_what_the_prior_proves_empty():
    """With a prior the coarse probe queries only the corners of cells the prior leaves open:
    the same box as probing every grid point and then dropping those cells (what the probe did
    before), from a fraction of the queries."""
    from phorhum_cli import camera
    from phorhum_cli.geometry.octree import Prior, _cells_to_refine, _drop_certain, find_bounds

    def body(p):
        return np.clip(_residual_field(p)[1], -1.0, 1.0)  # the probe's cells are 12.5 cm

    cfg = MeshConfig(resolution=128, coarse_resolution=16)
    field = lambda p: _residual_field(p)[0]  # noqa: E731
    prior = Prior(body, 0.2)
    box, q = find_bounds(field, cfg, prior=prior)
    # the reference: every grid point queried, then the prior's empty cells dropped
    vol, n = camera.box_bounds(), cfg.coarse_resolution
    axes = [np.linspace(vol[0, a], vol[1, a], n + 1) for a in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    step = (vol[1] - vol[0]) / n
    near = _cells_to_refine(field(g).reshape(n + 1, n + 1, n + 1), (vol[1] - vol[0]).max() / n, cfg.band)
    _drop_certain(near, vol[0], step, prior)
    idx = np.argwhere(near)
    lo = np.maximum(vol[0] + idx.min(0) * step - cfg.bbox_margin, vol[0])
    hi = np.minimum(vol[0] + (idx.max(0) + 1) * step + cfg.bbox_margin, vol[1])
    assert np.array_equal(box, np.stack([lo, hi]))
    assert q < 0.25 * len(g), (q, len(g))  # 847 of 4,913
