"""Union inside labels, shells and lofts on analytic shapes (no Anny)."""
import numpy as np
import trimesh

from phorhum_cli.synth import garments as G
from phorhum_cli.synth.scene import PlacedScene, Placement
from phorhum_cli.synth.subject import Component, Subject
from phorhum_cli.synth.textures import Material

RED = Material("solid", ((1.0, 0.0, 0.0),), grain=0.0)
BLUE = Material("solid", ((0.0, 0.0, 1.0),), grain=0.0)
IDENTITY = Placement(np.eye(3), np.zeros(3), 0.0, (0.0, 0.0), 2.8, 0.8, (0.0, 0.0))


def _comp(name, mesh, mat):
    v = np.asarray(mesh.vertices, dtype=np.float64)
    return Component(name, v, np.asarray(mesh.faces), v.copy(), mat)


def _body_with_garment():
    """A 'body' box and a 'garment' shell: a closed box over the body's upper half, 1 cm out."""
    body = trimesh.creation.box([0.4, 1.6, 0.3])
    for _ in range(4):  # fine faces, like a body mesh: visibility is decided per vertex
        body = body.subdivide()
    body.apply_translation([0, 0, 2.8])
    garment = trimesh.creation.box([0.42, 0.82, 0.32])
    garment.apply_translation([0, -0.4, 2.8])  # y down: the upper half
    return Subject("box", [_comp("body", body, RED), _comp("garment", garment, BLUE)])


def test_inside_any_component_on_nested_boxes():
    scene = PlacedScene(_body_with_garment(), IDENTITY)
    rng = np.random.default_rng(0)
    p = rng.uniform([-0.3, -1.0, 2.5], [0.3, 1.0, 3.1], size=(4000, 3))
    inside, _, _ = scene.query(p)
    q = p - [0, 0, 2.8]
    in_body = (np.abs(q) < [0.2, 0.8, 0.15]).all(1)
    in_garment = (np.abs(q - [0, -0.4, 0]) < [0.21, 0.41, 0.16]).all(1)
    truth = in_body | in_garment
    assert (inside == truth).mean() > 0.995


def test_visible_surface_samples_skip_the_covered_body():
    scene = PlacedScene(_body_with_garment(), IDENTITY)
    p, f, b = scene.sample_visible_surface(np.random.default_rng(1), 500)
    assert len(p) == 500
    alb = scene.albedo(f, b)
    q = p - [0, 0, 2.8]
    covered = (np.abs(q - [0, -0.4, 0]) < [0.205, 0.405, 0.155]).all(1)
    assert not covered.any()  # nothing sampled under the garment
    upper = q[:, 1] < -0.05
    assert np.allclose(alb[upper], [0, 0, 1])  # the garment colour on the upper half
    assert np.allclose(alb[q[:, 1] > 0.05], [1, 0, 0])


def test_closest_point_albedo_and_normal_direction():
    scene = PlacedScene(_body_with_garment(), IDENTITY)
    pts = np.array([[0.0, 0.6, 2.8 - 0.2], [0.0, -0.6, 2.8 - 0.2]])
    inside, closest, face = scene.query(pts)
    assert not inside.any()
    alb = scene.albedo(face, scene.barycentric(face, closest))
    assert np.allclose(alb[0], [1, 0, 0]) and np.allclose(alb[1], [0, 0, 1])
    assert np.allclose(closest[:, 2], [2.65, 2.64], atol=1e-4)


def test_offset_shell_is_closed_and_outward():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.2)
    v, n, f = sphere.vertices, sphere.vertex_normals, sphere.faces
    mask = v[:, 2] > 0.05
    sv, sf, src = G.offset_shell(v, n, f, mask, np.full(len(v), 0.01), smooth_iters=2)
    shell = trimesh.Trimesh(sv, sf, process=True)
    assert shell.is_watertight and shell.is_winding_consistent
    assert shell.volume > 0
    assert np.linalg.norm(sv[: len(sv) // 2], axis=1).min() > 0.2 + 0.005


def test_loft_is_closed_and_outward():
    angles = np.linspace(-np.pi, np.pi, 24, endpoint=False)
    centres = np.stack([np.zeros(5), np.zeros(5), np.linspace(1.0, 0.5, 5)], 1)
    v, f = G.loft(centres, np.full((5, 24), 0.2), angles)
    m = trimesh.Trimesh(v, f, process=True)
    assert m.is_watertight and m.volume > 0
    assert abs(m.volume - np.pi * 0.2 ** 2 * 0.5) < 0.01


def test_near_albedo_inside_a_garment_comes_from_the_garment():
    scene = PlacedScene(_body_with_garment(), IDENTITY)
    # inside the garment shell and the body, nearer the body's (hidden) front face than the
    # garment's: 2.8 - 0.15 = 2.65 is the body face, 2.64 the garment's
    p = np.array([[0.0, -0.4, 2.655], [0.0, 0.4, 2.66]])
    closest, face = scene.closest_visible(p)
    alb = scene.albedo(face, scene.barycentric(face, closest))
    assert np.allclose(alb[0], [0, 0, 1])  # garment, although the skin is nearer
    assert np.allclose(alb[1], [1, 0, 0])  # lower half: bare body
    assert abs(closest[0, 2] - 2.64) < 1e-4
