"""``phorhum synth`` argument errors: one line on stderr, exit code 2."""
import subprocess
import sys
from pathlib import Path

import pytest

from phorhum_cli.errors import ConfigError
from phorhum_cli.synth.config import SynthConfig

PHORHUM = Path(sys.executable).with_name("phorhum")


def _run(*args):
    return subprocess.run([str(PHORHUM), "synth", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, words", [
    (["--count", "0"], "count"),
    (["--count", "2", "--resolution", "0"], "resolution"),
    (["--count", "2", "--shard", "3/2"], "shard"),
    (["--count", "2", "--shard", "x"], "shard"),
    (["--count", "2", "--hdri-dir", "/nonexistent/hdri"], "HDRI"),
    (["--count", "2", "--split", "val"], "split"),
])
def test_bad_arguments_exit_2(tmp_path, args, words):
    r = _run("--out", str(tmp_path / "d"), *args)
    assert r.returncode == 2, r.stderr
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_unwritable_output_exits_2(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    import cv2
    import numpy as np

    hdri = tmp_path / "hdri"  # a tiny environment map of its own: the test stays fast
    hdri.mkdir()
    cv2.imwrite(str(hdri / "tiny.hdr"), np.ones((4, 8, 3), np.float32))
    r = _run("--out", str(f / "sub"), "--count", "1", "--resolution", "16", "--hdri-dir", str(hdri))
    assert r.returncode == 2 and "cannot write" in r.stderr


def test_config_validation():
    with pytest.raises(ConfigError, match="views-per-subject"):
        SynthConfig(views_per_subject=0)


def test_synth_runs_from_the_package_alone(tmp_path):
    """From a clone with nothing beside it: the CC0 lighting set ships in the package, so
    `phorhum synth --out DIR --count 4` writes four examples (each with its true body)."""
    import json

    from phorhum_cli.data import HDRI_DIR, SCENES_DIR

    assert len(list(HDRI_DIR.glob("*.exr")) + list(HDRI_DIR.glob("*.hdr"))) == 14
    assert len(list(SCENES_DIR.glob("*.jpg"))) == 3
    out = tmp_path / "d"
    r = subprocess.run([str(PHORHUM), "synth", "--out", str(out), "--count", "4", "--resolution", "32"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    files = sorted(out.glob("shard-*/ex-*.npz"))
    assert len(files) == 4
    from phorhum_cli.synth.dataset import load_example

    meta = load_example(files[0])["meta"]
    assert meta["body"]["format"] == "phorhum-body/1" and len(meta["body"]["bone_rotvecs"]) == 12
