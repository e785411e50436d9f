import math

import numpy as np

from phorhum_cli.render import sh as SH


def test_constant_environment_gives_constant_shading_equal_to_radiance():
    env = np.full((64, 128, 3), 0.7, dtype=np.float32)
    env[..., 2] = 0.2
    rot = SH.env_to_camera(1.3, 0.1, -0.05)
    sh9 = SH.project_envmap(env, rot, size=(64, 128))
    n = np.random.default_rng(0).normal(size=(100, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    s = SH.shading(n, sh9)
    assert np.allclose(s[:, 0], 0.7, atol=1e-3) and np.allclose(s[:, 2], 0.2, atol=1e-3)
    assert abs(sh9[0, 0] - 0.7 * math.sqrt(4 * math.pi)) < 1e-3
    assert np.abs(sh9[1:]).max() < 1e-3


def test_sky_hemisphere_shading_up_and_sideways():
    env = np.zeros((64, 128, 3), dtype=np.float32)
    env[:32] = 1.0  # upper half of the map: a white sky
    sh9 = SH.project_envmap(env, SH.env_to_camera(0.0), size=(64, 128))
    up = np.array([[0.0, -1.0, 0.0]])  # camera y points down
    side = np.array([[1.0, 0.0, 0.0]])
    assert abs(SH.shading(side, sh9)[0, 0] - 0.5) < 1e-3  # exact for SH9: l=2 term vanishes
    assert SH.shading(up, sh9)[0, 0] > 0.9
    assert SH.shading(-up, sh9)[0, 0] < 0.1


def test_background_lookup_matches_the_rotated_map():
    env = np.zeros((64, 128, 3), dtype=np.float32)
    env[:32] = 1.0
    d = np.array([[[0.0, -0.99, 0.141], [0.0, 0.99, 0.141]]])
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    bg = SH.render_background(env, SH.env_to_camera(0.4), d.astype(np.float32))
    assert bg[0, 0, 0] > 0.9 and bg[0, 1, 0] < 0.1
