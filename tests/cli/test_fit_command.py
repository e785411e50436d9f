"""`phorhum fit` end to end on a real photo, beside a reconstruction, and every bad input."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

PHORHUM = [sys.executable, "-m", "phorhum_cli"]
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def run(*args):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"})


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("fit")
    r = run("fit", EXAMPLES / "pifu_ryota.png", "-o", out, "--device", "cpu")
    return out, r


def test_fit_writes_body_files(fitted):
    out, r = fitted
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""  # tables and progress go to stderr; nothing (no Warp banner) on stdout
    d = out / "pifu_ryota"
    assert sorted(p.name for p in d.iterdir()) == ["body.glb", "body.json", "body_overlay.png"]
    assert f"result: {d}" in r.stderr.splitlines()  # the whole path, whatever the table's width
    rec = json.loads((d / "body.json").read_text())
    assert rec["format"] == "phorhum-body/1" and rec["converged"] is True and rec["facing"] == "camera"
    assert set(rec["phenotype"]) == {"gender", "age", "muscle", "weight", "height", "proportions"}
    assert len(rec["bone_rotvecs"]) == 14 and np.asarray(rec["rotation"]).shape == (3, 3)
    assert rec["mean_keypoint_residual_px"] < 6.0  # measured 1.7-1.9 px on this photo
    assert {"kp2d", "kp3d", "sil", "total"} <= set(rec["energies"])
    assert rec["fit_seconds"]["fit"] > 0 and rec["crop"]["transform"]["size"] == 512
    m = trimesh.load(d / "body.glb", force="mesh")
    assert len(m.vertices) == 13718 and abs(m.bounds[0][1]) < 1e-4  # standing on y = 0
    assert 1.5 < m.extents[1] < 2.0  # a plausible standing height, metres
    from PIL import Image

    assert Image.open(d / "body_overlay.png").size == (512, 512)


def test_fit_refuses_to_overwrite(fitted):
    out, _ = fitted
    before = (out / "pifu_ryota" / "body.json").read_bytes()
    r = run("fit", EXAMPLES / "pifu_ryota.png", "-o", out)
    assert r.returncode == 2 and "--overwrite" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert (out / "pifu_ryota" / "body.json").read_bytes() == before


def test_fit_joins_a_reconstruction(tmp_path, tiny_checkpoint):
    """Into a reconstruct result folder: the body files are added, its files kept, and body.glb
    uses the result's upright transform."""
    r = run("reconstruct", EXAMPLES / "pifu_ryota.png", "-c", tiny_checkpoint, "-r", "32", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    d = tmp_path / "pifu_ryota"
    before = sorted(p.name for p in d.iterdir())
    r = run("fit", EXAMPLES / "pifu_ryota.png", "-o", tmp_path)
    assert r.returncode == 0, r.stderr
    after = sorted(p.name for p in d.iterdir())
    assert after == sorted(before + ["body.glb", "body.json", "body_overlay.png"])
    res = json.loads((d / "result.json").read_text())
    rec = json.loads((d / "body.json").read_text())
    np.testing.assert_allclose(rec["upright_offset"], res["upright_offset"])


@pytest.mark.parametrize("case", ["no_person", "not_image", "missing"])
def test_bad_input(tmp_path, case):
    if case == "no_person":
        img = EXAMPLES / "opencv_home.jpg"  # a palace, nobody in it
    elif case == "not_image":
        img = tmp_path / "notes.png"
        img.write_text("hello")
    else:
        img = tmp_path / "nope.jpg"
    r = run("fit", img, "-o", tmp_path / "out")
    assert r.returncode == 2
    assert r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out" / img.stem).exists()


def test_reconstruct_with_body_prior(tmp_path):
    """A body-prior network reconstructs around the body it fits: with an untrained (near-zero)
    residual the mesh is the fitted body, written beside it (body.glb overlays mesh_albedo.glb)."""
    import dataclasses

    import torch

    from phorhum_cli.config import ModelConfig
    from phorhum_cli.io.checkpoints import save_model
    from phorhum_cli.model.phorhum import build_model

    torch.manual_seed(0)
    ck = tmp_path / "tiny-body.safetensors"
    save_model(build_model(dataclasses.replace(ModelConfig.tiny(), prior="body")), ck)
    r = run("reconstruct", EXAMPLES / "pifu_ryota.png", "-c", ck, "-r", "64", "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    d = tmp_path / "out" / "pifu_ryota"
    res = json.loads((d / "result.json").read_text())
    assert res["files"]["body"] == "body.json" and res["timings"]["body_fit_s"] > 0
    mesh = trimesh.load(d / "mesh_albedo.glb", force="mesh")
    body = trimesh.load(d / "body.glb", force="mesh")
    assert abs(mesh.extents[1] - body.extents[1]) < 0.05 * body.extents[1]
    from phorhum_cli.geometry.meshquery import MeshQuery

    dist, _ = MeshQuery(body.vertices, body.faces, winding=False).closest(mesh.vertices)
    assert float(np.median(dist)) < 0.02  # 64^3 marching cubes on a 2.2 m box: cells of ~3 cm
