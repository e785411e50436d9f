"""`phorhum evaluate` end to end on a tiny generated dataset, a scan, and bad input."""
import json
import sys

import numpy as np
import pytest
import trimesh
from PIL import Image

from phorhum_cli.cli.app import main
from phorhum_cli.config import ModelConfig
from phorhum_cli.eval.scan import load_scan, up_rotation
from phorhum_cli.io.checkpoints import save_model
from phorhum_cli.model.phorhum import build_model

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from synth_fixture import make_dataset  # noqa: E402


def run(monkeypatch, *args):
    monkeypatch.setattr(sys, "argv", ["phorhum", "evaluate", *map(str, args)])
    try:
        main()
    except SystemExit as exc:
        return exc.code
    return 0


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    make_dataset(root / "data", n=2, size=32)
    ckpt = root / "tiny.safetensors"
    save_model(build_model(ModelConfig.tiny()), ckpt)
    return root, ckpt


FAST = ["--resolution", "32", "--points", "5000", "--device", "cpu"]


def test_evaluate_writes_results_and_pictures(tiny, monkeypatch):
    root, ckpt = tiny
    out = root / "out"
    assert run(monkeypatch, "--data", root / "data", "--checkpoint", ckpt, "--out", out, *FAST) == 0
    rec = json.loads((out / "results.json").read_text())
    block = rec["checkpoints"][0]
    assert [r["example"] for r in block["rows"]] == ["ex-000000", "ex-000001"]
    m = block["mean"]
    # The untrained tiny net is a sphere of radius 0.5 at the box centre (geometric init); the GT
    # spheres have radius 0.4 and 0.5, so after similarity ICP the shapes match closely.
    assert m["iou"] > 0.9 and m["nc"] > 0.95 and m["ch"] < 1.0
    assert m["normals_lpips"] is None
    for r in block["rows"]:
        assert 0.0 <= r["normals_ssim"] <= 1.0 and r["albedo_psnr"] > 0
        img = Image.open(out / r["picture"])
        assert img.size == (7 * 32, 2 * 32)
    md = (out / "results.md").read_text()
    assert "| **mean** |" in md and "PIFuHD" in md and "n/a" in md
    # Roughness of the front normals: a smooth sphere against the GT sphere's normal map.
    assert "rough. ratio" in md and block["feature_interp"] == "bilinear"  # tiny's
    for r in block["rows"]:
        assert 0 < r["roughness_true_deg"] < 30 and 0 < r["roughness_pred_deg"] < 30
    assert m["roughness_ratio"] == pytest.approx(m["roughness_pred_deg"] / m["roughness_true_deg"])
    # What the union costs: the silhouettes' overlap, the colours where both are seen, and the
    # true mesh's own vertex albedo scored the same way (its ceiling).
    for r in block["rows"]:
        assert 0.0 < r["front_mask_iou"] <= 1.0 and 0.0 <= r["front_missed"] <= 1.0
        assert r["albedo_psnr_both"] >= r["albedo_psnr"] and r["normals_psnr_both"] >= r["normals_psnr"]
        assert r["albedo_psnr_true_vertex"] > r["albedo_psnr"]
    assert "front mask IoU" in md and "A PSNR true mesh" in md
    # No overwrite without --force; with it, fine.
    assert run(monkeypatch, "--data", root / "data", "--checkpoint", ckpt, "--out", out, *FAST) == 2
    assert run(monkeypatch, "--data", root / "data", "--checkpoint", ckpt, "--out", out, "--limit", "1",
               "--force", *FAST) == 0
    assert len(json.loads((out / "results.json").read_text())["checkpoints"][0]["rows"]) == 1


def test_ablation_mode_one_block_per_checkpoint(tiny, monkeypatch):
    root, ckpt = tiny
    out = root / "abl"
    assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "-c", ckpt, "--out", out,
               "--limit", "1", *FAST) == 0
    rec = json.loads((out / "results.json").read_text())
    assert [b["tag"] for b in rec["checkpoints"]] == ["0-tiny", "1-tiny"]


def test_feature_interp_override(tiny, monkeypatch, capsys):
    root, ckpt = tiny
    out = root / "interp"
    assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "--out", out, "--limit", "1",
               "--feature-interp", "bilinear", *FAST) == 0
    rec = json.loads((out / "results.json").read_text())
    assert rec["settings"]["feature_interp"] == "bilinear"
    assert rec["checkpoints"][0]["feature_interp"] == "bilinear"
    assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "--out", root / "interp2",
               "--feature-interp", "nearest", *FAST) == 2
    assert "--feature-interp" in capsys.readouterr().err


def test_bad_inputs_exit_2(tiny, monkeypatch, tmp_path, capsys):
    root, ckpt = tiny
    assert run(monkeypatch, "--data", tmp_path / "nope", "-c", ckpt, *FAST) == 2
    assert run(monkeypatch, "--data", tmp_path, "-c", ckpt, *FAST) == 2  # no dataset.json
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    assert run(monkeypatch, "--scan", bad, "-c", ckpt, "--out", tmp_path / "o", *FAST) == 2
    assert run(monkeypatch, "--data", root / "data", "-c", tmp_path / "missing.safetensors",
               "--out", tmp_path / "o2", *FAST) == 2
    err = capsys.readouterr().err
    assert "does not exist" in err and "Traceback" not in err


def test_scan_upright_and_units(tmp_path):
    # A z-up box 1.7 m tall in cm, front (-y in the file) -> camera frame: up = -y, metres.
    box = trimesh.creation.box(extents=(40.0, 20.0, 170.0))
    box.apply_translation((5.0, 0.0, 85.0))
    path = tmp_path / "p.ply"
    box.export(path)
    v, f, c = load_scan(path, unit="cm", up="z")
    ext = v.max(0) - v.min(0)
    assert np.allclose(ext, (0.4, 1.7, 0.2), atol=1e-5)
    assert np.allclose((v.max(0) + v.min(0)) / 2, (0.0, 0.0, 2.8), atol=1e-5)
    r = up_rotation("z")
    assert np.allclose(r @ (0, 0, 1), (0, -1, 0)) and np.allclose(r @ (0, -1, 0), (0, 0, -1))
    assert np.isclose(np.linalg.det(r), 1.0)


def test_evaluate_scan(tiny, monkeypatch, tmp_path):
    root, ckpt = tiny
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    m.apply_scale((1.0, 1.6, 1.0))  # 1.44 m tall
    m.visual.vertex_colors = np.tile([180, 90, 40, 255], (len(m.vertices), 1)).astype(np.uint8)
    path = tmp_path / "person.ply"
    m.export(path)
    out = tmp_path / "scan_out"
    assert run(monkeypatch, "--scan", path, "--scan-yaws", "180", "--render-size", "32", "-c", ckpt,
               "--out", out, *FAST) == 0
    rows = json.loads((out / "results.json").read_text())["checkpoints"][0]["rows"]
    assert [r["example"] for r in rows] == ["person-yaw180-light0", "person-yaw180-light1"]
    assert all(r["iou"] > 0.5 for r in rows)


def test_albedo_photo_scores_what_reconstruct_writes(tiny, monkeypatch, capsys):
    """--albedo photo: the seen side de-lit from the example's picture, so the shaded render
    reproduces the picture where it is seen (the untrained net's own colour does not)."""
    root, ckpt = tiny
    means = {}
    for src in ("network", "photo"):
        out = root / f"alb-{src}"
        assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "--out", out, "--albedo", src, *FAST) == 0
        rec = json.loads((out / "results.json").read_text())
        assert rec["settings"]["albedo"] == src
        means[src] = rec["checkpoints"][0]["mean"]
    # measured: shaded PSNR 11.6 -> 29.1 dB, albedo 11.2 -> 15.3 dB
    assert means["photo"]["shaded_psnr"] > means["network"]["shaded_psnr"] + 10.0
    assert means["photo"]["albedo_psnr"] > means["network"]["albedo_psnr"] + 2.0
    assert means["photo"]["ch"] == pytest.approx(means["network"]["ch"])  # the geometry is the same
    assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "--out", root / "alb-bad", "--albedo", "paint", *FAST) == 2
    assert "--albedo" in capsys.readouterr().err


def test_detector_matte_is_mediapipes_segmentation(monkeypatch, capsys, tiny):
    """--matte detector cuts the input out with MediaPipe's segmentation of the picture, as
    reconstruct does a photo's: on the held-out generated person it overlaps the true mask
    (IoU > 0.85, measured 0.96) without being it; a bad value is one line and exit 2."""
    from pathlib import Path

    from phorhum_cli.errors import ConfigError
    from phorhum_cli.eval.runner import example_matte, load_example

    ex = load_example(Path(__file__).resolve().parents[1] / "data" / "heldout_test_ex000000.npz")
    m = example_matte(ex, "detector")
    gt = ex.mask.astype(bool)
    iou = ((m > 0.5) & gt).sum() / ((m > 0.5) | gt).sum()
    assert m.shape == gt.shape and 0.0 <= m.min() and m.max() <= 1.0
    assert 0.85 < iou < 1.0, iou
    assert np.array_equal(example_matte(ex, "true"), gt.astype(np.float32))
    with pytest.raises(ConfigError):
        example_matte(ex, "paint")
    root, ckpt = tiny
    assert run(monkeypatch, "--data", root / "data", "-c", ckpt, "--out", root / "m-bad", "--matte", "paint", *FAST) == 2
    assert "--matte" in capsys.readouterr().err
