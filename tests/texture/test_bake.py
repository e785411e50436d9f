"""Albedo atlases: reload GLB and OBJ, sample at vertex UVs, compare to the albedo baked."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from phorhum_cli import camera
from phorhum_cli.texture import bake_albedo, bake_mesh_file, bake_result_dir, write_textured
from phorhum_cli.texture.atlas import cluster_decimate

sys.path.insert(0, str(Path(__file__).parent))
from result_fixture import make_result_dir  # noqa: E402


def albedo(p: np.ndarray) -> np.ndarray:
    """A smooth analytic albedo in [0.2, 0.8]."""
    return (0.5 + 0.3 * np.sin(6.0 * (p - np.array(camera.BOX_CENTER)))).astype(np.float32)


def _sphere(sub: int = 4):
    m = trimesh.creation.icosphere(subdivisions=sub, radius=0.4)
    m.vertices += np.array(camera.BOX_CENTER)
    return m


def _sample(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup of (S, S, C) at uv (N, 2), v up."""
    S = texture.shape[0]
    x = uv[:, 0] * S - 0.5
    y = (1.0 - uv[:, 1]) * S - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    c = lambda yy, xx: texture[np.clip(yy, 0, S - 1), np.clip(xx, 0, S - 1)]  # noqa: E731
    return ((1 - fx) * (1 - fy) * c(y0, x0) + fx * (1 - fy) * c(y0, x0 + 1)
            + (1 - fx) * fy * c(y0 + 1, x0) + fx * fy * c(y0 + 1, x0 + 1))


def _tex_of(mesh) -> tuple[np.ndarray, np.ndarray]:
    img = mesh.visual.material.baseColorTexture if hasattr(mesh.visual.material, "baseColorTexture") \
        else mesh.visual.material.image
    return np.asarray(img.convert("RGB"), np.float64) / 255.0, np.asarray(mesh.visual.uv, np.float64)


@pytest.fixture(scope="module")
def baked_files(tmp_path_factory):
    m = _sphere()
    b = bake_albedo(m.vertices, m.faces, size=256, albedo_fn=albedo, normals=m.vertex_normals)
    out = tmp_path_factory.mktemp("bake")
    return b, write_textured(b, out, "sphere")


def test_texture_at_vertex_uvs_matches_albedo(baked_files):
    b, _ = baked_files
    err = np.abs(_sample(b.texture, b.uv) - albedo(b.vertices))
    assert err.mean() < 0.02 and np.percentile(err, 99) < 0.08


@pytest.mark.parametrize("kind", ["glb", "obj"])
def test_reloaded_mesh_samples_to_albedo(baked_files, kind):
    _, paths = baked_files
    mesh = trimesh.load(paths[kind], force="mesh", process=False)
    tex, uv = _tex_of(mesh)
    assert len(uv) == len(mesh.vertices)
    err = np.abs(_sample(tex, uv) - albedo(np.asarray(mesh.vertices)))
    assert err.mean() < 0.025


def test_obj_material_does_not_darken_texture(baked_files):
    _, paths = baked_files
    mtl = paths["mtl"].read_text()
    assert "Kd 1.0 1.0 1.0" in mtl and "map_Kd sphere.png" in mtl
    assert paths["texture"].exists()


def test_the_obj_atlas_is_the_glbs_own_png(baked_files):
    """The atlas is encoded once: stem.png is the PNG embedded in stem.glb, and it holds the
    baked texture (8-bit)."""
    from PIL import Image

    from phorhum_cli.texture.bake import glb_image

    b, paths = baked_files
    png = paths["texture"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and png == glb_image(paths["glb"].read_bytes())
    got = np.asarray(Image.open(paths["texture"]).convert("RGB"), np.float64) / 255.0
    assert got.shape == b.texture.shape and np.abs(got - b.texture).max() <= 0.5 / 255 + 1e-6
    assert glb_image(b"not a glb") is None and glb_image(paths["glb"].read_bytes(), index=1) is None


def test_no_background_texel_in_or_next_to_charts(baked_files):
    import cv2

    b, _ = baked_files
    ring = cv2.dilate(b.covered.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    vals = b.texture[ring]
    # The field lies in [0.2, 0.8]: a black (0) or white (1) background texel would stand out.
    assert vals.min() > 0.15 and vals.max() < 0.85
    assert b.covered.mean() > 0.3  # charts fill a fair share of the atlas


def test_decimation_hits_target_and_keeps_shape():
    m = _sphere(sub=6)  # 81920 faces
    v, f, _ = cluster_decimate(m.vertices, m.faces, 10000)
    assert 5000 < len(f) <= 11500
    r = np.linalg.norm(v - np.array(camera.BOX_CENTER), axis=1)
    assert np.abs(r - 0.4).max() < 0.02


def test_bare_mesh_bakes_vertex_colours(tmp_path):
    m = _sphere()
    col = albedo(m.vertices)
    m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=(col * 255).astype(np.uint8))
    src = tmp_path / "ball.ply"
    m.export(src)
    paths = bake_mesh_file(src, tmp_path / "out", size=256)
    mesh = trimesh.load(paths["glb"], force="mesh", process=False)
    tex, uv = _tex_of(mesh)
    assert np.abs(_sample(tex, uv) - albedo(np.asarray(mesh.vertices))).mean() < 0.03


def test_bake_result_dir_queries_the_network(tmp_path):
    import torch

    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.texture import model_albedo_fn
    from phorhum_cli.io.images import load_image

    d = make_result_dir(tmp_path)
    paths = bake_result_dir(d, size=256, device="cpu")
    assert {"mesh_textured_glb", "mesh_textured_obj", "albedo_atlas"} <= set(paths)
    mesh = trimesh.load(paths["mesh_textured_glb"], force="mesh", process=False)
    tex, uv = _tex_of(mesh)
    # Back to the camera frame to query the network at the same points.
    off = np.array(json.loads((d / "result.json").read_text())["upright_offset"])
    cam = (np.asarray(mesh.vertices) - off) * np.array([1.0, -1.0, -1.0])
    fn = model_albedo_fn(load_model(tmp_path / "tiny.safetensors"), load_image(d / "input.png"), torch.device("cpu"))
    assert np.abs(_sample(tex, uv) - fn(cam)).mean() < 0.03
    # Same frame as the vertex-coloured mesh of the reconstruction.
    ref = trimesh.load(d / "mesh_albedo.glb", force="mesh", process=False)
    assert np.allclose(mesh.bounds, ref.bounds, atol=0.02)


def test_bake_cli(tmp_path):
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    d = make_result_dir(tmp_path)
    r = CliRunner().invoke(app, ["bake", str(d), "--size", "128", "--device", "cpu"])
    assert r.exit_code == 0, r.output
    assert (d / "mesh_textured.glb").exists() and (d / "mesh_textured.png").exists()
    # baked already: a second bake refuses and leaves the atlas alone unless asked
    stamp = (d / "mesh_textured.png").stat().st_mtime_ns
    r = CliRunner().invoke(app, ["bake", str(d), "--size", "128", "--device", "cpu"])
    assert type(r.exception).__name__ == "OutputError" and "mesh_textured.glb already exists" in str(r.exception)
    assert (d / "mesh_textured.png").stat().st_mtime_ns == stamp
    r = CliRunner().invoke(app, ["bake", str(d), "--size", "128", "--device", "cpu", "--overwrite"])
    assert r.exit_code == 0, r.output
    # a mesh file: its <stem>_textured files beside it are not replaced either
    glb = d / "mesh_albedo.glb"
    r = CliRunner().invoke(app, ["bake", str(glb), "--size", "64"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["bake", str(glb), "--size", "64"])
    assert type(r.exception).__name__ == "OutputError" and "mesh_albedo_textured.glb already exists" in str(r.exception)


def test_bake_bad_inputs_are_mesh_errors(tmp_path):
    from phorhum_cli.errors import MeshError

    plain = tmp_path / "plain.ply"
    _sphere(2).export(plain)
    with pytest.raises(MeshError, match="no vertex colours"):
        bake_mesh_file(plain, tmp_path / "o", size=64)
    junk = tmp_path / "junk.obj"
    junk.write_text("this is not a mesh\n")
    with pytest.raises(MeshError):
        bake_mesh_file(junk, tmp_path / "o", size=64)
    (tmp_path / "d").mkdir()
    with pytest.raises(MeshError, match="not a phorhum result directory"):
        bake_result_dir(tmp_path / "d", size=64)


@pytest.mark.parametrize("parts", [1, 4])
def test_unwrap_in_bands_keeps_every_face_and_overlaps_no_chart(parts):
    """unwrap's bands (xatlas meshes segmented in parallel): every face keeps its vertices, the
    uvs lie in the atlas, and the charts of different bands do not overlap (the union of the
    rasterised faces covers what their areas add up to)."""
    from phorhum_cli.texture.atlas import rasterize_uv, unwrap

    m = trimesh.creation.icosphere(subdivisions=4, radius=0.4)  # 5,120 faces
    v = m.vertices * np.array([1.0, 2.5, 0.7])
    vmap, af, uv = unwrap(v, m.faces, 512, parts=parts)
    assert af.shape == m.faces.shape and np.array_equal(vmap[af], m.faces)
    assert uv.min() >= 0.0 and uv.max() <= 1.0
    t = uv[af]  # (F, 3, 2)
    area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                        - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1])).sum()
    face_id, _ = rasterize_uv(uv, af, 1024)
    covered = (face_id >= 0).mean()
    assert area > 0.3 and covered == pytest.approx(area, rel=0.03), (area, covered)


def test_a_layout_made_ahead_bakes_the_same_atlas():
    """bake_albedo(layout=): the decimation and unwrap made first (as reconstruct --texture makes
    them on its second core) give the same atlas, uvs and normals as one bake; a layout made for
    another query grid, or for another mesh, is not used (the bake makes its own)."""
    from phorhum_cli.texture.atlas import quadric_decimate
    from phorhum_cli.texture.bake import decimate_for_atlas, layout_atlas

    m = _sphere(sub=5)  # 20480 faces, decimated to 10000
    one = bake_albedo(m.vertices, m.faces, size=256, albedo_fn=albedo, normals=m.vertex_normals, query_size=128)
    lay = layout_atlas(decimate_for_atlas(m.vertices, m.faces), 256, 128)
    two = bake_albedo(m.vertices, m.faces, size=256, albedo_fn=albedo, normals=m.vertex_normals, query_size=128,
                      layout=lay)
    assert len(two.faces) == 10000
    for a, b in ((one.vertices, two.vertices), (one.uv, two.uv), (one.texture, two.texture), (one.normals, two.normals)):
        assert np.array_equal(a, b)
    # the nearest-vertex transfer is the decimation's own
    nv = quadric_decimate(m.vertices, m.faces, 10000, np.asarray(m.vertex_normals))[2]
    assert np.array_equal(np.asarray(m.vertex_normals)[lay.nearest], nv)
    assert not lay.fits(m.vertices, m.faces, 256, 256, 10000)  # another query grid
    other = _sphere(sub=4)
    assert not lay.fits(other.vertices, other.faces, 256, 128, 10000)
    three = bake_albedo(other.vertices, other.faces, size=256, albedo_fn=albedo, query_size=128, layout=lay)
    assert len(three.faces) == len(other.faces)  # 5120 faces: its own, undecimated
