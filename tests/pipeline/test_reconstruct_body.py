"""reconstruct with a body-prior network: the fitted body carries the shape; a failed fit falls
back to the body-free network (or stops when there is none)."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import PhorhumError
from phorhum_cli.io.checkpoints import save_model
from phorhum_cli.model.phorhum import build_model

PHOTO = Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png"


@pytest.fixture(scope="module")
def body_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    p = tmp_path_factory.mktemp("ck") / "tiny-body.safetensors"
    save_model(build_model(dataclasses.replace(ModelConfig.tiny(), prior="body")), p)
    return p


@pytest.fixture()
def failing_fit(monkeypatch):
    """Every body fit reports that it did not converge."""
    from phorhum_cli.body import photo

    real = photo.fit_crop

    def fit_crop(*a, **k):
        fit, lm, t = real(*a, **k)
        fit.converged = False
        return fit, lm, t

    monkeypatch.setattr(photo, "fit_crop", fit_crop)


def test_residual_off_gives_the_body(body_ckpt, tmp_path, monkeypatch):
    """With f's output forced to zero the mesh is the fitted body's surface (median 1 cm at 64^3)."""
    import trimesh

    from phorhum_cli.geometry.meshquery import MeshQuery
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.pipeline import reconstruct

    model = load_model(body_ckpt)
    model.field.residual_scale = 0.0
    rec = reconstruct(PHOTO, tmp_path, checkpoint=body_ckpt, resolution=64, model=model)
    d = Path(rec["out_dir"])
    assert rec["prior"] == "body"
    assert rec["warnings"] == []  # a full-body photo: nothing to warn about
    body = trimesh.load(d / "body.glb", force="mesh")
    surf = np.load(d / "surface.npz")
    mesh = trimesh.load(d / "mesh_albedo.glb", force="mesh")
    dist, _ = MeshQuery(body.vertices, body.faces, winding=False).closest(mesh.vertices)
    assert float(np.median(dist)) < 0.01 and float(np.percentile(dist, 95)) < 0.03
    assert len(surf["vertices"]) == len(mesh.vertices)
    # the photo albedo (its back of the head told from the face by the fitted body's facing) is
    # the one bake rebuilds from the folder, body.json included
    from phorhum_cli.texture.photo_albedo import photo_albedo_of_result, result_forward

    assert result_forward(d) is not None
    assert np.abs(photo_albedo_of_result(d).vertex_albedo() - surf["albedo_photo"]).max() < 1e-6
    # ... and its colours matched on the body: every vertex of the body's own surface placed in
    # the body's rest frame (Anny's mean shape in the A-pose: z up, 1.6 m tall)
    can = surf["body_canonical"]
    assert can.shape == surf["vertices"].shape and np.isfinite(can).all()
    assert 1.4 < np.ptp(can[:, 2]) < 1.8, np.ptp(can[:, 2])

    # reconstruct rigs the surface in a worker thread beside the photo albedo: its avatar.glb
    # holds the same geometry, skin and colours as rigging the finished folder afresh
    import shutil

    from phorhum_cli.avatar.animation import rig_result_dir

    again = tmp_path / "again"
    shutil.copytree(d, again)
    rig_result_dir(again, overwrite=True)
    assert _glb_binary(again / "avatar.glb") == _glb_binary(d / "avatar.glb")


def test_textured_avatar_rigged_ahead_is_the_folder_rigged_afresh(body_ckpt, tmp_path):
    """reconstruct --texture makes the bake's unwrap and rigs the atlas mesh on the second core
    (pipeline.reconstruct): the avatar is the one rigging the finished folder gives, and the
    atlas the one baking the folder again gives."""
    import shutil

    from phorhum_cli.avatar.animation import rig_result_dir
    from phorhum_cli.pipeline import reconstruct
    from phorhum_cli.texture import bake_result_dir

    rec = reconstruct(PHOTO, tmp_path, checkpoint=body_ckpt, resolution=64, texture=True, texture_size=256)
    d = Path(rec["out_dir"])
    assert rec["files"]["avatar"] == "avatar.glb" and (d / "mesh_textured_atlas.npz").exists()
    again = tmp_path / "again"
    shutil.copytree(d, again)
    bake_result_dir(again, size=256)
    a, b = np.load(d / "mesh_textured_atlas.npz"), np.load(again / "mesh_textured_atlas.npz")
    assert all(np.array_equal(a[k], b[k]) for k in ("vertices", "faces", "uv"))
    rig_result_dir(again, overwrite=True)
    assert _glb_binary(again / "avatar.glb") == _glb_binary(d / "avatar.glb")


def _glb_binary(path: Path) -> bytes:
    """The BIN chunk of a .glb (vertices, weights, colours; the JSON chunk also holds timings)."""
    import struct

    data = path.read_bytes()
    (n_json,) = struct.unpack("<I", data[12:16])
    (n_bin,) = struct.unpack("<I", data[20 + n_json:24 + n_json])
    assert n_bin > 1000
    return data[28 + n_json:28 + n_json + n_bin]


def test_failed_fit_falls_back_to_body_free(body_ckpt, tmp_path, failing_fit, caplog):
    from phorhum_cli.io.checkpoints import BODY_FREE_WEIGHTS
    from phorhum_cli.pipeline import reconstruct

    rec = reconstruct(PHOTO, tmp_path, checkpoint=body_ckpt, resolution=32)
    assert rec["prior"] == "ellipsoid (fallback: no usable body fit)"
    assert rec["checkpoint"] == str(BODY_FREE_WEIGHTS)
    assert not (Path(rec["out_dir"]) / "body.json").exists()
    assert "did not converge" in caplog.text
    saved = json.loads((Path(rec["out_dir"]) / "result.json").read_text())
    assert saved["prior"] == rec["prior"]
    assert len(saved["warnings"]) == 1 and "did not converge" in saved["warnings"][0]


def test_half_body_photo_warns_that_legs_are_guessed(body_ckpt, tmp_path, caplog):
    """The upper half of the example photo: no knee or ankle is visible, so the result says the
    legs are guessed (stderr and result.json), and still reconstructs."""
    from phorhum_cli.io.images import load_image, save_png
    from phorhum_cli.pipeline import reconstruct

    img = load_image(PHOTO)
    half = tmp_path / "upper_half.png"
    save_png(half, img[: int(img.shape[0] * 0.45)])
    rec = reconstruct(half, tmp_path / "out", checkpoint=body_ckpt, resolution=32)
    assert rec["prior"] == "body"
    assert len(rec["warnings"]) == 1 and "does not show the person's legs" in rec["warnings"][0]
    assert "guessed" in caplog.text


def test_small_person_warns_that_detail_is_lost(body_ckpt, tmp_path, caplog):
    """The example photo at 96 px: the person is 83 px tall, under the network's 128² crop, so
    the result says the details come out blurred (stderr and result.json), and still
    reconstructs; at its own 512 px there is no such warning (test_residual_off_gives_the_body)."""
    from PIL import Image

    from phorhum_cli.pipeline import SMALL_PERSON_PX, reconstruct, small_person_warning

    small = tmp_path / "small.png"
    Image.open(PHOTO).convert("RGB").resize((96, 96), Image.LANCZOS).save(small)
    rec = reconstruct(small, tmp_path / "out", checkpoint=body_ckpt, resolution=32)
    tall = [w for w in rec["warnings"] if "px tall" in w]
    assert len(tall) == 1 and f"at least {SMALL_PERSON_PX} px" in tall[0]
    h = rec["crop"]["box"][3] - rec["crop"]["box"][1]
    assert 60 < h < SMALL_PERSON_PX and f"only {h:.0f} px tall" in tall[0]
    assert "px tall" in caplog.text
    assert small_person_warning({"box": [0, 10, 50, 10 + SMALL_PERSON_PX]}) is None
    assert small_person_warning(None) is None


def test_failed_fit_without_fallback_stops(body_ckpt, tmp_path, failing_fit, monkeypatch):
    from phorhum_cli.io import checkpoints
    from phorhum_cli.pipeline import reconstruct

    monkeypatch.setattr(checkpoints, "BODY_FREE_WEIGHTS", tmp_path / "none.safetensors")
    with pytest.raises(PhorhumError, match="did not converge"):
        reconstruct(PHOTO, tmp_path / "out", checkpoint=body_ckpt, resolution=32)
    assert not (tmp_path / "out" / "pifu_ryota").exists()


def test_the_surface_stays_inside_the_photos_matte(tmp_path):
    """The fitted body alone (f off) sticks out of the person's outline in places; with the
    silhouette bound (``--silhouette``) no vertex projects farther than the margin (1 px of this crop)
    and 1.5 px more outside the detector's matte, without it some lie 5 px and more outside.
    result.json records it."""
    from phorhum_cli import camera
    from phorhum_cli.config import MeshConfig
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.io.images import load_image
    from phorhum_cli.pipeline import reconstruct

    torch.manual_seed(0)
    body_ckpt = tmp_path / "tiny-body-matted.safetensors"  # a matted network: it sees the matte
    save_model(build_model(dataclasses.replace(ModelConfig.tiny(), prior="body", input_matte=True)), body_ckpt)
    model = load_model(body_ckpt)
    model.field.residual_scale = 0.0
    outside = {}
    for on in (True, False):
        rec = reconstruct(PHOTO, tmp_path / str(on), checkpoint=body_ckpt, resolution=64, model=model, silhouette=on)
        d = Path(rec["out_dir"])
        assert rec["stats"]["silhouette"] is on
        from phorhum_cli.geometry.silhouette import SilhouetteBound

        matte = load_image(d / "photo_matte.png")[..., 0].astype(np.float32) / 255.0
        v = np.load(d / "surface.npz")["vertices"]
        # how far outside the matte each vertex projects, in pixels of the matte
        px = SilhouetteBound(matte, margin=0.0)(v) / (2.0 / matte.shape[0] * v[:, 2] / camera.FOCAL)
        outside[on] = (float(px.max()), float((px > 2.0).mean()), MeshConfig().silhouette_margin * matte.shape[0])
    # measured: with it at most 2.1 px out (margin 1.1 px + marching cubes' interpolation), 0.04 %
    # of the vertices beyond 2 px; without it up to 7.7 px out, 4 % beyond 2 px
    assert outside[True][0] < outside[True][2] + 1.5 and outside[True][1] < 0.002, outside
    assert outside[False][0] > 5.0 and outside[False][1] > 0.01, outside


def test_prefetch_builds_the_body_once_in_a_worker_thread(monkeypatch):
    """reconstruct starts the body set-up beside detection; the main thread's get_body waits for
    that build instead of making a second body."""
    import threading

    from phorhum_cli import pipeline
    from phorhum_cli.body import model as body_model

    built = []
    real_init = body_model.AnnyBody.__init__

    def init(self, *a, **k):
        built.append(threading.current_thread().name)
        real_init(self, *a, **k)

    monkeypatch.setattr(body_model.AnnyBody, "__init__", init)
    monkeypatch.setattr(body_model, "_cache", {})
    monkeypatch.setattr(pipeline, "_PREFETCHED", set())
    thread = pipeline.prefetch_body_setup("cpu")
    assert thread is not None and thread.name == "phorhum-prefetch"
    assert pipeline.prefetch_body_setup("cpu") is None  # once per device and process
    thread.join(timeout=120)
    assert not thread.is_alive() and built == ["phorhum-prefetch"]
    body = body_model.get_body("cpu")
    assert built == ["phorhum-prefetch"] and body.n_vertices > 10_000  # the main thread reuses it

    # Asked for while the worker is still at it, the body is still built only once (by whichever
    # thread takes the lock first; in reconstruct, detection runs in between).
    monkeypatch.setattr(body_model, "_cache", {})
    monkeypatch.setattr(pipeline, "_PREFETCHED", set())
    built.clear()
    thread = pipeline.prefetch_body_setup("cpu")
    body = body_model.get_body("cpu")
    thread.join(timeout=120)
    assert len(built) == 1 and body_model.get_body("cpu") is body
