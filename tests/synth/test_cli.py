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

    hdri = tmp_path / "hdri"  # a tiny environment map: the test must not need ../shared
    hdri.mkdir()
    cv2.imwrite(str(hdri / "tiny.hdr"), np.ones((4, 8, 3), np.float32))
    r = _run("--out", str(f / "sub"), "--count", "1", "--resolution", "16", "--hdri-dir", str(hdri))
    assert r.returncode == 2 and "cannot write" in r.stderr


def test_config_validation():
    with pytest.raises(ConfigError, match="views-per-subject"):
        SynthConfig(views_per_subject=0)
