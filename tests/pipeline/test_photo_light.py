"""A photo as a light source: read from its person's crop (as reconstruct reads it), else the scene."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.errors import ConfigError, NoPersonError

PHOTO = Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png"


def _scene() -> np.ndarray:
    yy, xx = np.mgrid[0:160, 0:240]
    return (np.stack([xx / 240, yy / 160, 0.5 + 0 * xx], -1) * 255).astype(np.uint8)  # no person


def test_person_photo_gives_reconstructs_own_light_and_scene_the_whole_image(tiny_checkpoint, tmp_path):
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.io.images import load_image
    from phorhum_cli.light import estimate_light
    from phorhum_cli.pipeline import photo_light, reconstruct

    if not PHOTO.exists():
        pytest.skip("examples/pifu_ryota.png missing")
    model = load_model(tiny_checkpoint)
    rec = reconstruct(PHOTO, tmp_path, checkpoint=tiny_checkpoint, resolution=32, device="cpu", model=model)
    own = np.asarray(json.loads((Path(rec["out_dir"]) / "light.json").read_text())["code"], np.float32)
    code, kind = photo_light(model, load_image(PHOTO), "photo")
    assert kind == "person" and np.abs(code - own).max() < 1e-6
    whole, kind = photo_light(model, load_image(PHOTO), "photo", light_from="scene")
    assert kind == "scene" and np.abs(whole - own).max() > 1e-5  # the uncropped photo reads differently
    code, kind = photo_light(model, _scene(), "scene")
    assert kind == "scene" and np.abs(code - estimate_light(model, _scene())).max() < 1e-6
    with pytest.raises(NoPersonError):
        photo_light(model, _scene(), "scene", light_from="person")
    with pytest.raises(ConfigError, match="light-from"):
        photo_light(model, _scene(), "scene", light_from="sky")


def test_light_cli_bad_light_from_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-c", "from phorhum_cli.cli.app import main; main()", "light", str(PHOTO),
                        "-o", str(tmp_path / "l.json"), "--light-from", "sky", "--device", "cpu"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "light-from" in err[0] and "Traceback" not in r.stderr
    assert not (tmp_path / "l.json").exists()
