"""The silhouette bound (geometry/silhouette.py): the matte's cone as a lower bound on the SDF."""
import numpy as np
import pytest
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from phorhum_cli import camera
from phorhum_cli.config import MeshConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.geometry.octree import Prior, dense_grid, extract_mesh
from phorhum_cli.geometry.silhouette import SilhouetteBound, carved_field, photo_matte, smooth_max

C = np.array(camera.BOX_CENTER)
S = 256


def disk_matte(radius_ndc: float) -> np.ndarray:
    """A disk of radius ``radius_ndc`` (NDC units) centred on the image, (S, S) bool."""
    uu, vv = camera.pixel_ndc(S, S)
    return uu ** 2 + vv ** 2 <= radius_ndc ** 2


def test_distance_to_the_cone_in_metres():
    """A disk matte of NDC radius 0.3: at depth z the cone's radius is 0.3 z / FOCAL; h is the
    lateral distance to it (within a pixel's worth of metres), negative inside."""
    hull = SilhouetteBound(disk_matte(0.3), margin=0.0)
    z = float(C[2])
    r_cone = 0.3 * z / camera.FOCAL
    px_m = 2.0 / S * z / camera.FOCAL  # one pixel in metres at z
    for r, sign in ((r_cone + 0.1, 1), (r_cone + 0.02, 1), (r_cone - 0.05, -1)):
        p = np.array([[r, 0.0, z], [0.0, r, z], [-r / np.sqrt(2), r / np.sqrt(2), z]], np.float32)
        h = hull(p)
        assert np.all(np.sign(h) == sign), h
        assert np.abs(h - (r - r_cone)).max() < 1.5 * px_m, (h, r - r_cone)
    # beyond the crop's edge the distance keeps growing
    far = hull(np.array([[2.0 * z / camera.FOCAL, 0.0, z]], np.float32))[0]
    assert far > (2.0 - 0.3) * z / camera.FOCAL - 2 * px_m
    n = hull.normals(np.array([[r_cone, 0.0, z]], np.float32))[0]
    assert n[0] > 0.95  # the cone's outward normal, across the ray


def sphere(p):
    return (np.linalg.norm(p - C, axis=1) - 0.45).astype(np.float32)


@pytest.mark.parametrize("blend", [0.0, 0.02])
def test_octree_with_the_cone_is_the_dense_carved_field_and_stays_inside(blend):
    """A 0.45 m sphere seen through a matte narrower than it (NDC radius 0.25, the cone ~0.32 m
    across at the centre): the carved field's octree mesh equals marching cubes of the dense grid
    of max(sdf, h) with and without the hull in the octree's prior, it lies inside the cone (up to
    a voxel), and with the hull in the prior the coarse probe drops the cells outside the cone:
    a tighter box (0.82 instead of 1.31 m across here; its finer voxels cost 0-2 % more queries)."""
    hull = SilhouetteBound(disk_matte(0.25), margin=0.0)

    def carved(p):  # max(sdf, h), or its smooth version
        return smooth_max(sphere(p), hull(p), blend)[0]

    def body(p):  # a loose prior around the sphere, so the hull bound is what spares the outside
        return np.clip(sphere(p), -0.3, 0.3)

    cfg = MeshConfig(resolution=128, coarse_resolution=16)
    plain = extract_mesh(carved, cfg, prior=Prior(body, 0.05))
    bounded = extract_mesh(carved, cfg, prior=Prior(body, 0.05, hull=hull, blend=blend))
    for mesh in (plain, bounded):
        vals, vox = dense_grid(carved, mesh.stats.bounds, 128)
        v, f, _, _ = marching_cubes(vals, 0.0, spacing=(vox,) * 3)
        assert len(mesh.vertices) == len(v) and len(mesh.faces) == len(f)
        assert np.abs(mesh.vertices - (v + mesh.stats.bounds[0])).max() < 1e-5
    assert hull(bounded.vertices).max() < vox
    # the sphere was cut: its silhouette is the matte's disk, not its own 0.45 m outline
    uv = camera.project_np(bounded.vertices)
    assert np.linalg.norm(uv, axis=1).max() < 0.25 + 2.0 / S
    width = lambda m: float(np.ptp(m.stats.bounds[:, 0]))  # noqa: E731
    assert width(bounded) < 0.8 * width(plain), (width(bounded), width(plain))


def test_the_crops_padding_is_not_background():
    """A portrait cut at the photo's bottom edge: below it (the crop's padding) the matte counts
    as the person's, so what the photo does not show is not cut away."""
    m = np.zeros((64, 64), np.float32)
    m[10:40, 20:44] = 1.0  # the person, down to the photo's bottom edge at crop row 40
    tf = {"scale": 1.0, "offset": [0.0, 0.0], "size": 64}
    out = photo_matte(m, tf, (40, 64, 3))
    assert out[50, 5] == 1.0 and out[20, 5] == 0.0 and out[20, 30] == 1.0
    assert photo_matte(m, None, None) is not None


def test_bad_mattes_are_refused_and_an_empty_one_says_so():
    with pytest.raises(ConfigError):
        SilhouetteBound(np.ones((10, 12)))
    with pytest.raises(ConfigError):
        SilhouetteBound(np.ones((16, 16)), margin=0.7)
    with pytest.raises(ConfigError):
        MeshConfig(silhouette_margin=-0.1)
    assert SilhouetteBound(np.zeros((16, 16))).empty


def test_smooth_max_bounds_and_weights():
    a = np.linspace(-0.05, 0.05, 101).astype(np.float32)
    b = np.zeros_like(a)
    v, w = smooth_max(a, b, 0.02)
    assert np.all(v >= np.maximum(a, b) - 1e-7) and np.all(v <= np.maximum(a, b) + 0.02 / 4 + 1e-7)
    far = np.abs(a) > 0.0201
    assert np.allclose(v[far], np.maximum(a, b)[far]) and set(np.unique(w[far])) <= {0.0, 1.0}
    assert abs(float(w[50]) - 0.5) < 1e-6  # equal fields: half each


def test_inflation_reaches_the_outline_and_leaves_the_middle():
    """A 0.30 m sphere seen through a disk matte slightly wider than its outline (the field lies
    inside the matte's edge, as the network's does): lowered by 8 mm along the rim's rays (band
    2 cm), the outline moves out by ~8 mm (within a voxel) and stays inside the cone, while the
    sphere's front pole, 0.3 m inside the outline, stays where it was; the octree mesh of the
    inflated field is marching cubes of its dense grid."""
    z = float(C[2])
    r_sphere = 0.30
    # the outline of the sphere is the tangent cone: its NDC radius is that of r / sqrt(z² - r²)
    ndc = camera.FOCAL * r_sphere / np.sqrt(z ** 2 - r_sphere ** 2)
    hull = SilhouetteBound(disk_matte(ndc + 0.02), margin=0.0)

    def ball(p):
        return (np.linalg.norm(p - C, axis=1) - r_sphere).astype(np.float32)

    cfg = MeshConfig(resolution=128, coarse_resolution=16)
    meshes = {}
    for tau in (0.0, 0.008):
        def field(p, tau=tau):
            return carved_field(ball(p), hull(p), 0.0, tau, 0.02)

        mesh = extract_mesh(field, cfg, prior=Prior(lambda p: np.clip(ball(p), -0.3, 0.3), 0.05 + tau, hull=hull))
        vals, vox = dense_grid(field, mesh.stats.bounds, 128)
        v, f, _, _ = marching_cubes(vals, 0.0, spacing=(vox,) * 3)
        assert len(mesh.vertices) == len(v) and np.abs(mesh.vertices - (v + mesh.stats.bounds[0])).max() < 1e-5
        assert hull(mesh.vertices).max() < vox
        meshes[tau] = (mesh.vertices, vox)
    (v0, vox0), (v1, vox1) = meshes[0.0], meshes[0.008]
    # the outline: the largest lateral angle from the optical axis, as a lateral distance at the centre's depth
    lateral = lambda v: float(np.linalg.norm(camera.project_np(v), axis=1).max()) * z / camera.FOCAL  # noqa: E731
    grown = lateral(v1) - lateral(v0)
    assert abs(grown - 0.008) < max(vox0, vox1), grown
    front = lambda v: float(v[:, 2].min())  # noqa: E731
    assert abs(front(v1) - front(v0)) < 0.5 * max(vox0, vox1), (front(v0), front(v1))
