"""Meshing in bfloat16 (MeshConfig.precision): the same surface as in float32, recorded."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from phorhum_cli.config import MeshConfig, ModelConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.model.phorhum import build_model
from phorhum_cli.pipeline import reconstruct_image


def test_bf16_mesh_lies_on_the_float32_mesh():
    from scipy.spatial import cKDTree

    torch.manual_seed(0)
    cfg = ModelConfig.tiny()
    m = build_model(cfg).eval()
    torch.nn.init.normal_(m.field.out.weight, 0.0, 0.05)  # a residual that bends the ellipsoid
    img = (np.random.default_rng(0).random((cfg.image_size, cfg.image_size, 3)) * 255).astype(np.uint8)
    a = reconstruct_image(m, img, MeshConfig(resolution=64, precision="fp32"))
    b = reconstruct_image(m, img, MeshConfig(resolution=64, precision="bf16"))
    assert a.stats["precision"] == "fp32" and b.stats["precision"] == "bf16"
    assert len(a.faces) > 1000
    da, nn = cKDTree(b.vertices).query(a.vertices)
    d = np.r_[da, cKDTree(a.vertices).query(b.vertices)[0]]
    voxel = float((a.vertices.max(0) - a.vertices.min(0)).max()) / 64
    assert d.mean() < 0.02 * voxel, (d.mean(), voxel)  # ~0.1 mm on a ~2 cm voxel
    assert np.percentile(d, 99) < 0.2 * voxel
    assert d.max() < voxel  # where the surface nearly touches itself a cell may flip
    assert m.field.frozen_bf16 is False  # meshing switched it back
    # the colour pass in bfloat16 too: normals and albedo of the nearest vertex as in float32
    assert b.normals.dtype == np.float32 and np.allclose(np.linalg.norm(b.normals, axis=1), 1.0, atol=1e-4)
    close = da < 0.01 * voxel
    ang = np.degrees(np.arccos(np.clip((a.normals[close] * b.normals[nn[close]]).sum(1), -1.0, 1.0)))
    assert close.mean() > 0.5 and ang.mean() < 1.0, (close.mean(), ang.mean())
    assert np.abs(a.albedo[close] - b.albedo[nn[close]]).mean() < 0.01


def test_precision_is_checked():
    with pytest.raises(ConfigError):
        MeshConfig(precision="fp16")


def test_on_surface_sees_the_final_mesh_before_the_colour_pass(monkeypatch):
    """reconstruct_image(on_surface=): called once, with the vertices and faces the result
    keeps, before the colour pass starts (reconstruct rigs the avatar from there)."""
    from phorhum_cli import pipeline

    torch.manual_seed(0)
    cfg = ModelConfig.tiny()
    m = build_model(cfg).eval()
    img = (np.random.default_rng(1).random((cfg.image_size, cfg.image_size, 3)) * 255).astype(np.uint8)
    order: list = []
    real = pipeline._batched_query

    def colour(*a, **k):
        order.append("colour")
        return real(*a, **k)

    monkeypatch.setattr(pipeline, "_batched_query", colour)
    seen = []
    rec = reconstruct_image(m, img, MeshConfig(resolution=32, precision="fp32"),
                            on_surface=lambda v, f: (order.append("surface"), seen.append((v.copy(), f.copy()))))
    assert order == ["surface", "colour"]
    assert len(rec.faces) > 100
    assert np.array_equal(seen[0][0], rec.vertices) and np.array_equal(seen[0][1], rec.faces)
