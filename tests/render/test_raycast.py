import numpy as np
import trimesh

from phorhum_cli import camera
from phorhum_cli.render.raycast import RayCaster


def _two_spheres(concentric: bool):
    a = trimesh.creation.icosphere(subdivisions=3, radius=0.5 if concentric else 0.3)
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    a.apply_translation([0, 0, 2.8])
    b.apply_translation([0, 0, 2.8 if concentric else 3.5])
    v = np.concatenate([a.vertices, b.vertices])
    f = np.concatenate([a.faces, b.faces + len(a.vertices)])
    colour = np.concatenate([np.zeros(len(a.faces)), np.ones(len(b.faces))])  # face -> layer id
    return v, f, colour


def test_first_and_last_hit_of_two_spheres_in_a_row():
    v, f, layer = _two_spheres(concentric=False)
    dirs = camera.ray_directions(32, 32).reshape(-1, 3)
    first, last = RayCaster(v, f).first_and_last_hits(dirs)
    centre = 16 * 32 + 16
    assert first.hit[centre] and last.hit[centre]
    assert layer[first.face[centre]] == 0 and layer[last.face[centre]] == 1
    assert abs(first.t[centre] - 2.5) < 0.01 and abs(last.t[centre] - 3.8) < 0.01
    assert np.allclose(first.bary[first.hit].sum(1), 1.0)
    assert not first.hit[0]


def test_concentric_spheres_first_and_last_hits_are_on_the_outer_layer():
    v, f, layer = _two_spheres(concentric=True)
    dirs = camera.ray_directions(32, 32).reshape(-1, 3)
    first, last = RayCaster(v, f).first_and_last_hits(dirs)
    assert first.hit.sum() > 50
    assert (layer[first.face[first.hit]] == 0).all() and (layer[last.face[last.hit]] == 0).all()
    centre = 16 * 32 + 16
    assert abs(first.t[centre] - 2.3) < 0.01 and abs(last.t[centre] - 3.3) < 0.01


def test_rays_split_over_threads_hit_what_one_thread_hits(monkeypatch):
    """Large ray batches are traced on several threads: the same faces, barycentrics and depths."""
    from phorhum_cli.render import raycast

    m = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    caster = RayCaster(m.vertices + np.array([0.0, 0.0, 2.5]), m.faces)
    rng = np.random.default_rng(0)
    d = np.column_stack([rng.uniform(-0.25, 0.25, (3000, 2)), np.ones(3000)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.zeros_like(d)
    monkeypatch.setattr(raycast, "PARALLEL_MIN_RAYS", 10 ** 9)
    one = caster.first_hits(o, d)
    monkeypatch.setattr(raycast, "PARALLEL_MIN_RAYS", 500)
    monkeypatch.setattr(raycast, "_cores", lambda: 3)
    split = caster.first_hits(o, d)
    assert 0.3 < one.hit.mean() < 1.0
    for a, b in ((one.hit, split.hit), (one.face, split.face), (one.bary, split.bary), (one.t, split.t)):
        assert np.array_equal(a, b)
