"""Light codes and relighting: same code reproduces the shaded colours, another changes them."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "texture"))
from result_fixture import make_result_dir  # noqa: E402

from phorhum_cli.errors import LightError  # noqa: E402


@pytest.fixture()
def result(tmp_path):
    return make_result_dir(tmp_path), tmp_path / "tiny.safetensors"


def _model(ck):
    from phorhum_cli.io.checkpoints import load_model

    return load_model(ck)


def test_same_code_reproduces_shaded_colours(result):
    from phorhum_cli.light import relight_colours

    d, ck = result
    z = np.load(d / "surface.npz")
    _, shaded = relight_colours(_model(ck), z["albedo"], z["normals"], z["code"])
    assert np.abs(shaded - np.clip(z["albedo"] * z["shading"], 0, 1)).max() < 1e-5


def test_other_code_changes_colours(result):
    from phorhum_cli.light import relight_colours

    d, ck = result
    z = np.load(d / "surface.npz")
    other = z["code"] + np.linspace(-2, 2, z["code"].size).astype(np.float32)
    _, shaded = relight_colours(_model(ck), z["albedo"], z["normals"], other)
    assert np.abs(shaded - np.clip(z["albedo"] * z["shading"], 0, 1)).mean() > 1e-3


def test_light_file_roundtrip_and_bad_shapes(tmp_path):
    from phorhum_cli.light import load_light, save_light

    code = np.arange(16, dtype=np.float32) / 10
    p = save_light(tmp_path / "l.json", code, source="x")
    assert np.allclose(load_light(p, 16), code)
    assert json.loads(p.read_text())["sh9"] is None
    with pytest.raises(LightError, match="expects 8"):
        load_light(p, 8)
    bad = tmp_path / "bad.json"
    for text in ("{not json", json.dumps({"code": [[1, 2], [3, 4]]}), json.dumps({"code": "abc"}),
                 json.dumps({"format": "x"}), json.dumps({"code": [1, None]})):
        bad.write_text(text)
        with pytest.raises(LightError):
            load_light(bad, 16)
    with pytest.raises(LightError, match="does not exist"):
        load_light(tmp_path / "missing.json")


def test_estimate_light_from_scene_photo(tiny_checkpoint):
    from phorhum_cli.light import estimate_light

    rng = np.random.default_rng(1)
    scene = (rng.random((120, 200, 3)) * 255).astype(np.uint8)  # wide, no person
    code = estimate_light(_model(tiny_checkpoint), scene)
    assert code.shape == (16,) and np.all(np.isfinite(code))


def test_relight_result_dir_writes_everything_and_textured(result, tmp_path):
    from phorhum_cli.light import relight_result_dir
    from phorhum_cli.texture import bake_result_dir

    d, ck = result
    bake_result_dir(d, size=128)
    model = _model(ck)
    code = np.load(d / "surface.npz")["code"]
    paths = relight_result_dir(d, code + 0.5, tmp_path / "relit", model, frames=4, size=96)
    for k in ("mesh_relit", "front", "back", "turntable", "light", "textured_glb"):
        assert paths[k].exists(), k
    from PIL import Image
    strip = np.asarray(Image.open(paths["turntable"]))
    assert strip.shape == (48, 4 * 48, 3)
    # No partial output on failure: wrong code size leaves nothing behind.
    with pytest.raises(LightError):
        relight_result_dir(d, code[:8], tmp_path / "relit2", model)
    assert not (tmp_path / "relit2").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".relit2")]


def test_relight_cli(result, tmp_path):
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app
    from phorhum_cli.light import save_light

    d, ck = result
    lf = save_light(tmp_path / "l.json", np.zeros(16, np.float32))
    r = CliRunner().invoke(app, ["relight", str(d), "--light", str(lf), "-o", str(tmp_path / "o"),
                                 "--frames", "2", "--device", "cpu"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "relit_turntable.png").exists()
    import gc

    from phorhum_cli.io import memory

    memory.pause_gc()  # as the executable does for `light`: the command turns it back on
    try:
        r = CliRunner().invoke(app, ["light", str(d / "input.png"), "-o", str(tmp_path / "m.json"),
                                     "--checkpoint", str(ck), "--device", "cpu"])
        assert r.exit_code == 0, r.output
        assert gc.isenabled()
    finally:
        memory._gc_paused = False
        gc.unfreeze()
        gc.enable()
    assert len(json.loads((tmp_path / "m.json").read_text())["code"]) == 16
    # a light file given as the photo: a ConfigError (one line, exit 2 from main) naming the
    # option it belongs to, before any work
    from phorhum_cli.errors import ConfigError

    r = CliRunner().invoke(app, ["relight", str(d), "--from", str(lf), "-o", str(tmp_path / "o2")])
    assert isinstance(r.exception, ConfigError) and f"--light {lf}" in str(r.exception), r.output
    assert not (tmp_path / "o2").exists()


class _Shading:
    """A stand-in shading network: s(n) = base + slope * max(n_z, 0), the same in every channel."""

    def __init__(self, base: float, slope: float = 0.0):
        from types import SimpleNamespace

        self.base, self.slope, self.cfg = base, slope, SimpleNamespace(illum_dim=16)

    def shade(self, n, code):
        return self.base + self.slope * n[..., 2:3].clamp(min=0.0).expand_as(n)


def test_exposure_gain_brings_a_bright_light_into_the_training_range():
    from phorhum_cli.light.code import exposure_gain
    from phorhum_cli.render.sh import EXPOSURE_PEAK_MAX, EXPOSURE_Q75_RANGE

    code = np.zeros(16, np.float32)
    assert EXPOSURE_Q75_RANGE[1] == 1.2 and EXPOSURE_PEAK_MAX == 1.7  # what synth exposes to
    assert exposure_gain(_Shading(0.5), code) == 1.0  # dim: kept
    assert exposure_gain(_Shading(1.1), code) == 1.0  # within the range: kept
    assert abs(exposure_gain(_Shading(3.0), code) - 0.4) < 1e-6  # 75th percentile 3 -> 1.2
    # directional: 75th percentile of max(n_z, 0) is 0.5 -> 1.55, peak 2.3 -> the peak bound 1.7 / 2.3
    assert abs(exposure_gain(_Shading(0.8, 1.5), code) - 1.7 / 2.3) < 0.005


def test_relight_exposure_scales_the_shading_and_is_recorded(result, tmp_path):
    from phorhum_cli.light import fit_sh9, relight_colours, relight_result_dir
    from phorhum_cli.light.code import exposure_gain

    d, ck = result
    model = _model(ck)
    z = np.load(d / "surface.npz")
    code = z["code"] + 0.5
    paths = relight_result_dir(d, code, tmp_path / "half", model, frames=2, size=64, exposure=0.5)
    rec = json.loads((tmp_path / "half" / "relight.json").read_text())
    assert rec["exposure"] == {"gain": 0.5, "mode": "given"}
    s, _ = relight_colours(model, z["albedo"], z["normals"], code)
    with np.load(paths["relit"]) as r:
        assert np.abs(r["shading"] - 0.5 * s).max() < 1e-5
        assert np.abs(r["shaded"] - np.clip(z["albedo"] * 0.5 * s, 0, 1)).max() < 1e-5
    light = json.loads(paths["light"].read_text())
    sh9, _ = fit_sh9(model, code)
    assert light["exposure_gain"] == 0.5 and np.abs(np.asarray(light["sh9"]) - 0.5 * sh9).max() < 1e-6
    relight_result_dir(d, code, tmp_path / "auto", model, frames=2, size=64)
    rec = json.loads((tmp_path / "auto" / "relight.json").read_text())
    assert rec["exposure"]["mode"] == "auto" and abs(rec["exposure"]["gain"] - exposure_gain(model, code)) < 1e-9
    with pytest.raises(LightError, match="positive"):
        relight_result_dir(d, code, tmp_path / "neg", model, exposure=-1.0)
    assert not (tmp_path / "neg").exists()


def test_relight_cli_exposure_option(result, tmp_path):
    import subprocess

    d, ck = result
    from phorhum_cli.light import save_light

    lf = save_light(tmp_path / "l.json", np.zeros(16, np.float32))
    for bad in ("bright", "0", "-2", "nan"):
        r = subprocess.run([sys.executable, "-c", "from phorhum_cli.cli.app import main; main()", "relight", str(d),
                            "--light", str(lf), "-o", str(tmp_path / "o"), "--exposure", bad, "--device", "cpu"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
        assert len(err) == 1 and "--exposure" in err[0] and "Traceback" not in r.stderr
        assert not (tmp_path / "o").exists()


def test_relight_cli_says_where_the_light_came_from_and_its_exposure(result, tmp_path):
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app
    from phorhum_cli.cli.common import exposure_line
    from phorhum_cli.light import save_light

    d, ck = result
    lf = save_light(tmp_path / "l.json", np.zeros(16, np.float32))
    r = CliRunner().invoke(app, ["relight", str(d), "--light", str(lf), "-o", str(tmp_path / "o"),
                                 "--frames", "2", "--device", "cpu", "--exposure", "0.5"])
    assert r.exit_code == 0, r.output
    assert "light: read from the light file; exposure x0.50 (--exposure)" in " ".join(r.output.split())
    line = exposure_line({"light_from": "scene", "exposure": {"gain": 0.33, "mode": "auto"}})
    assert line.startswith("light: read from the whole scene photo; exposure x0.33: the light is brighter")
    assert exposure_line({"light_from": "person", "exposure": {"gain": 1.0, "mode": "auto"}}) == \
        "light: read from the person in the photo; exposure x1.00"
