"""SH9 light: the fit recovers a known SH light, the file's frame is Y-up, every light file carries it."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parents[1] / "texture"))
from result_fixture import make_result_dir  # noqa: E402

from phorhum_cli.errors import ConfigError  # noqa: E402
from phorhum_cli.light.sh9 import UPRIGHT_FROM_CAMERA, eval_sh9, fibonacci_sphere, fit_sh9  # noqa: E402


class StandInShading:
    """Stands in for Phorhum's shading network: ``shade(normals (1, N, 3), code (1, L))`` with
    camera-frame normals, like s(n, l), returning ``fn(n_camera)`` (1, N, 3); the code is ignored."""

    def __init__(self, fn, illum_dim: int = 4):
        self.fn = fn
        self.cfg = SimpleNamespace(illum_dim=illum_dim)

    def shade(self, normals: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        n_cam = normals[0].double().numpy()  # (N, 3)
        return torch.from_numpy(np.asarray(self.fn(n_cam), np.float64))[None].float()  # (1, N, 3)


def to_up(n_cam: np.ndarray) -> np.ndarray:
    """Camera-frame normals (N, 3) -> Y-up ones, as the exported meshes."""
    return n_cam @ UPRIGHT_FROM_CAMERA.T


CODE = np.zeros(4, np.float32)


def test_fibonacci_sphere_is_unit_and_even():
    d = fibonacci_sphere(10000)
    assert d.shape == (10000, 3)
    assert np.abs(np.linalg.norm(d, axis=1) - 1).max() < 1e-12
    assert np.abs(d.mean(0)).max() < 1e-3  # no side favoured
    assert np.abs(d.T @ d / len(d) - np.eye(3) / 3).max() < 1e-3  # second moments of the uniform sphere
    with pytest.raises(ConfigError, match="at least 9"):
        fibonacci_sphere(5)


def test_fit_recovers_known_sh_light():
    rng = np.random.default_rng(0)
    known = rng.normal(size=(9, 3)) * np.array([1.0] + [0.4] * 3 + [0.2] * 5)[:, None]
    known[0] += 2.0
    coeffs, err = fit_sh9(StandInShading(lambda n: eval_sh9(known, to_up(n))), CODE, n_dirs=10000)
    assert coeffs.shape == (9, 3)
    assert np.linalg.norm(coeffs - known) / np.linalg.norm(known) < 1e-3
    assert err < 1e-5  # float32 shading is the only residual


def test_light_from_above_is_clamped_cosine_on_plus_y():
    """s = max(0, n . up) with up = camera -y: SH9 projection of the clamped cosine along +Y.

    Zonal coefficients sqrt(pi)/2, sqrt(pi/3), sqrt(5 pi)/8 (Ramamoorthi & Hanrahan); the l=2
    zonal term along y is -Y20/2 - (sqrt(3)/2) Y22 in this basis.
    """
    def above(n_cam):
        return np.repeat(np.clip(-n_cam[:, 1:2], 0, None), 3, axis=1)

    coeffs, err = fit_sh9(StandInShading(above), CODE, n_dirs=10000)
    c = coeffs[:, 0]
    z2 = math.sqrt(5 * math.pi) / 8
    expect = np.array([math.sqrt(math.pi) / 2, math.sqrt(math.pi / 3), 0, 0, 0, 0, -z2 / 2, 0,
                       -z2 * math.sqrt(3) / 2])
    assert np.abs(c - expect).max() < 2e-3, c.round(4)
    # the clamped cosine is not exactly SH9: the residual is the energy above l = 2
    kept = math.pi / 4 + math.pi / 3 + 5 * math.pi / 64
    assert abs(err - math.sqrt(1 - kept / (2 * math.pi / 3))) < 2e-3
    d = fibonacci_sphere(4000)
    top = d[np.argmax(eval_sh9(coeffs, d)[:, 0])]
    assert top[1] > 0.99  # brightest normal is +Y (camera -y)


@pytest.mark.parametrize("cam_axis, cam_sign, k", [(2, -1.0, 2), (0, 1.0, 3), (1, 1.0, 1)])
def test_camera_axes_map_to_y_up_coefficients(cam_axis, cam_sign, k):
    """Light towards the camera (camera -z) -> +Y10 (z towards the camera); camera +x -> +Y11;
    camera +y (down) -> -Y1-1."""
    def lobe(n_cam):
        return np.repeat(1.0 + cam_sign * n_cam[:, cam_axis:cam_axis + 1], 3, axis=1)

    coeffs, err = fit_sh9(StandInShading(lobe), CODE, n_dirs=2000)
    want = {2: 1.0, 3: 1.0, 1: -1.0}[k] * math.sqrt(4 * math.pi / 3)  # 1 + n_i = sqrt(4pi) Y00 + sqrt(4pi/3) Y1
    assert abs(coeffs[k, 0] - want) < 1e-4 and abs(coeffs[0, 0] - math.sqrt(4 * math.pi)) < 1e-4
    assert np.abs(np.delete(coeffs[:, 0], [0, k])).max() < 1e-4 and err < 1e-5


def test_tiny_network_fit_holds_on_other_directions():
    from phorhum_cli.config import ModelConfig
    from phorhum_cli.light import shade_normals
    from phorhum_cli.model.phorhum import build_model

    torch.manual_seed(0)
    model = build_model(ModelConfig.tiny()).eval()
    code = np.linspace(-1, 1, model.cfg.illum_dim).astype(np.float32)
    coeffs, err = fit_sh9(model, code, n_dirs=4000)
    assert coeffs.shape == (9, 3) and np.all(np.isfinite(coeffs)) and 0 <= err < 0.5
    rng = np.random.default_rng(1)
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)  # random Y-up normals, not the fitted ones
    s = shade_normals(model, (d @ UPRIGHT_FROM_CAMERA.T).astype(np.float32), code)  # camera = R^T up = R up
    held = np.linalg.norm(eval_sh9(coeffs, d) - s) / np.linalg.norm(s)
    assert abs(held - err) < 0.2 * err + 1e-4


def test_light_cli_writes_sh9(tmp_path, tiny_checkpoint):
    from PIL import Image
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.light import load_light

    yy, xx = np.mgrid[0:64, 0:80]
    img = tmp_path / "scene.png"
    Image.fromarray(np.stack([xx * 3, yy * 4, 128 + 0 * xx], -1).astype(np.uint8)).save(img)
    out = tmp_path / "light.json"
    r = CliRunner().invoke(app, ["light", str(img), "-o", str(out), "--checkpoint", str(tiny_checkpoint),
                                 "--device", "cpu"])
    assert r.exit_code == 0, r.output
    rec = json.loads(out.read_text())
    sh9 = np.asarray(rec["sh9"], np.float64)
    assert sh9.shape == (9, 3) and np.all(np.isfinite(sh9))
    assert 0 <= rec["sh9_rel_error"] < 0.5 and rec["sh9_convention"]["n_dirs"] == 10000
    assert "Y-up" in rec["sh9_convention"]["frame"] and "-z" in rec["sh9_convention"]["frame"]
    assert "null" not in rec["note"]
    # the numbers in the file are the fit of this checkpoint's shading under this code
    code = load_light(out, 16)
    again, err = fit_sh9(load_model(tiny_checkpoint), code, n_dirs=10000)
    assert np.abs(again - sh9).max() < 1e-9 and abs(err - rec["sh9_rel_error"]) < 1e-9
    # the file is there now: a second run refuses (OutputError, the file untouched) unless asked
    before = out.read_bytes()
    r = CliRunner().invoke(app, ["light", str(img), "-o", str(out), "--checkpoint", str(tiny_checkpoint),
                                 "--device", "cpu", "--light-from", "person"])
    # (CliRunner sees the typed error; phorhum's entry point turns it into one line and exit 2)
    assert type(r.exception).__name__ == "OutputError" and "already exists; pass --overwrite" in str(r.exception), r.output
    assert out.read_bytes() == before
    r = CliRunner().invoke(app, ["light", str(img), "-o", str(out), "--checkpoint", str(tiny_checkpoint),
                                 "--device", "cpu", "--overwrite"])
    assert r.exit_code == 0, r.output


def test_reconstruct_light_json_carries_sh9(tmp_path, tiny_checkpoint, person_image):
    from phorhum_cli.pipeline import reconstruct

    rec = reconstruct(person_image, tmp_path, checkpoint=tiny_checkpoint, resolution=64, device="cpu",
                      detect=False)
    light = json.loads((tmp_path / "person" / rec["files"]["light"]).read_text())
    assert np.asarray(light["sh9"]).shape == (9, 3) and np.all(np.isfinite(light["sh9"]))
    assert 0 <= light["sh9_rel_error"] < 0.5 and light["sh9_convention"]["n_dirs"] == 10000
    assert len(light["code"]) == 16 and light["checkpoint"] == str(tiny_checkpoint)


def test_save_light_without_fit_says_why_null(tmp_path):
    from phorhum_cli.light import save_light

    rec = json.loads(save_light(tmp_path / "l.json", np.zeros(16, np.float32)).read_text())
    assert rec["sh9"] is None and rec["sh9_rel_error"] is None and "null" in rec["note"]


def test_relight_light_json_carries_sh9(tmp_path):
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.light import relight_result_dir

    d = make_result_dir(tmp_path)
    code = np.full(16, 0.3, np.float32)
    model = load_model(tmp_path / "tiny.safetensors")
    paths = relight_result_dir(d, code, tmp_path / "relit", model, frames=1, size=32)
    light = json.loads(paths["light"].read_text())
    want, err = fit_sh9(model, code)
    assert np.abs(np.asarray(light["sh9"]) - want).max() < 1e-9 and abs(light["sh9_rel_error"] - err) < 1e-9
