"""A tiny analytic dataset in the ``phorhum-synth/1`` format: two-tone spheres near the box centre.

Every label is exact (ray-sphere intersections for the images, |x - c| < r for inside), which
makes it the fixture of the training tests and the benchmark, and a quick smoke test for a new
training set-up (``write_sphere_dataset(folder, 8)`` then ``phorhum train --data folder``).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import camera


def _albedo(points: np.ndarray, center: np.ndarray, c_front: np.ndarray, c_back: np.ndarray) -> np.ndarray:
    """Front half (towards the camera, z < c_z) one colour, back half the other: (N, 3)."""
    front = points[..., 2] < center[2]
    return np.where(front[..., None], c_front, c_back).astype(np.float32)


def sphere_example(rng: np.random.Generator, resolution: int, n_samples: int = 2048) -> dict[str, np.ndarray]:
    """One example dict with every array of the format for a random sphere."""
    R = resolution
    c = np.asarray(camera.BOX_CENTER) + rng.uniform(-0.15, 0.15, 3) * np.array([1, 1, 0.5])
    r = float(rng.uniform(0.3, 0.45))
    c_front, c_back = rng.uniform(0.1, 0.9, 3), rng.uniform(0.1, 0.9, 3)
    light = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.8, -0.2), -1.0])
    light /= np.linalg.norm(light)

    d = camera.ray_directions(R, R)  # (R, R, 3)
    b = d @ c
    disc = b * b - (c @ c - r * r)
    mask = disc > 0
    sq = np.sqrt(np.maximum(disc, 0))
    x_f = (b - sq)[..., None] * d
    x_b = (b + sq)[..., None] * d
    n_f = (x_f - c) / r
    alb_f = np.where(mask[..., None], _albedo(x_f, c, c_front, c_back), 0)
    alb_b = np.where(mask[..., None], _albedo(x_b, c, c_front, c_back), 0)
    shade = 0.35 + 0.65 * np.clip((n_f * -light).sum(-1), 0, None)
    bg = rng.uniform(0.0, 1.0, 3)
    image = np.where(mask[..., None], alb_f * shade[..., None], bg)

    def u8(a):
        return np.clip(a * 255 + 0.5, 0, 255).astype(np.uint8)

    dirs = rng.normal(size=(n_samples, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    surf = c + r * dirs
    near = surf + rng.normal(scale=0.03, size=surf.shape)
    lo, hi = camera.box_bounds()
    uni = rng.uniform(lo, hi, size=(n_samples, 3))
    inside = lambda p: (np.linalg.norm(p - c, axis=1) < r).astype(np.uint8)  # noqa: E731
    return {
        "image": u8(image), "albedo_front": u8(alb_f), "albedo_back": u8(alb_b),
        "normal_front": np.where(mask[..., None], n_f, 0).astype(np.float16),
        "mask": mask.astype(np.uint8), "sh9": np.zeros((9, 3), np.float32),
        "surface_points": surf.astype(np.float32), "surface_normals": dirs.astype(np.float32),
        "surface_albedo": _albedo(surf, c, c_front, c_back),
        "near_points": near.astype(np.float32), "near_inside": inside(near),
        "near_albedo": _albedo(surf, c, c_front, c_back),
        "uniform_points": uni.astype(np.float32), "uniform_inside": inside(uni),
        "mesh_vertices": np.zeros((0, 3), np.float32), "mesh_faces": np.zeros((0, 3), np.int32),
        "mesh_albedo": np.zeros((0, 3), np.float32),
        "meta": np.array(json.dumps({"center": c.tolist(), "radius": r})),
    }


def write_sphere_dataset(folder: Path, n: int, resolution: int = 64, seed: int = 0,
                         n_samples: int = 2048) -> list[Path]:
    """Write ``n`` sphere examples as DIR/dataset.json + DIR/shard-0000/ex-XXXXXX.npz."""
    folder = Path(folder)
    shard = folder / "shard-0000"
    shard.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        p = shard / f"ex-{i:06d}.npz"
        np.savez(p, **sphere_example(rng, resolution, n_samples))
        paths.append(p)
    (folder / "dataset.json").write_text(json.dumps(
        {"format": "phorhum-synth/1", "split": "train", "resolution": resolution, "count": n,
         "source": "phorhum_cli.train.toy spheres"}))
    return paths
