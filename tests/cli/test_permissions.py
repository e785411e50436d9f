"""Results follow the user's umask: under umask 022 every file a command writes is 0644 and
every folder 0755, whatever temporary names (tempfile: 0600 / 0700) it was staged under."""
from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "texture"))
from result_fixture import make_result_dir  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture()
def umask_022():
    old = os.umask(0o022)
    try:
        yield
    finally:
        os.umask(old)


def modes(root: Path) -> dict[str, int]:
    """Return relative path -> permission bits of ``root`` and everything below it."""
    out = {".": stat.S_IMODE(root.stat().st_mode)}
    for p in root.rglob("*"):
        out[str(p.relative_to(root))] = stat.S_IMODE(p.lstat().st_mode)
    return out


# Each case: (tmp_path, tiny checkpoint, person image) -> (argv, folder holding everything it wrote).
# Inputs come from the shared fixtures (conftest, tests/texture/result_fixture.py) at toy sizes.

def _reconstruct(tmp, ck, person):
    return ["reconstruct", str(person), "-c", str(ck), "--no-detect", "-r", "64", "--device", "cpu",
            "-o", str(tmp / "out")], tmp / "out"


def _bake(tmp, ck, person):
    d = make_result_dir(tmp)
    return ["bake", str(d), "--size", "64", "-o", str(tmp / "out"), "--device", "cpu"], tmp / "out"


def _relight(tmp, ck, person):
    from phorhum_cli.light import save_light

    d = make_result_dir(tmp)
    lf = save_light(tmp / "l.json", np.full(16, 0.1, np.float32))
    return ["relight", str(d), "--light", str(lf), "--frames", "2", "-o", str(tmp / "out"),
            "--device", "cpu"], tmp / "out"


def _composite(tmp, ck, person):
    from phorhum_cli.io.images import save_png

    d = make_result_dir(tmp)
    yy, xx = np.mgrid[0:120, 0:180]
    save_png(tmp / "scene.png", np.stack([xx / 180, yy / 120, 0.5 + 0 * xx], -1).astype(np.float32))
    return ["composite", str(tmp / "scene.png"), str(d), "-o", str(tmp / "out" / "group.png"),
            "--device", "cpu"], tmp / "out"


def _detect(tmp, ck, person):
    return ["detect", str(EXAMPLES / "pifu_ryota.png"), "--matte", "--size", "128",
            "-o", str(tmp / "out")], tmp / "out"


def _fit(tmp, ck, person):
    return ["fit", str(EXAMPLES / "pifu_ryota.png"), "--device", "cpu", "-o", str(tmp / "out")], tmp / "out"


COMMANDS = [
    pytest.param(_reconstruct, id="reconstruct"),
    pytest.param(_bake, id="bake"),
    pytest.param(_relight, id="relight"),
    pytest.param(_composite, id="composite"),
    pytest.param(_detect, id="detect"),
    pytest.param(_fit, id="fit"),
]


@pytest.mark.parametrize("case", COMMANDS)
def test_outputs_follow_umask_022(case, umask_022, tmp_path, tiny_checkpoint, person_image):
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    argv, out = case(tmp_path, tiny_checkpoint, person_image)
    r = CliRunner().invoke(app, argv)
    assert r.exit_code == 0, (r.output, r.exception)
    found = modes(out)
    assert len(found) > 1, found  # the command wrote something
    wrong = {k: oct(m) for k, m in found.items()
             if m != (0o755 if (out / k).is_dir() else 0o644)}
    assert not wrong, wrong
    assert not [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]  # no staging left


@pytest.mark.parametrize("mask, file_mode, dir_mode", [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700),
                                                       (0o002, 0o664, 0o775)])
def test_atomic_temp_names_follow_any_umask(tmp_path, mask, file_mode, dir_mode):
    from phorhum_cli.io.atomic import current_umask, mkdtemp, mkstemp, staged_dir

    old = os.umask(mask)
    try:
        assert current_umask() == mask and os.umask(mask) == mask  # reading it left it as it was
        fd, f = mkstemp(dir=tmp_path)
        os.close(fd)
        d = mkdtemp(dir=tmp_path)
        with staged_dir(tmp_path / "result") as tmp:
            (tmp / "x.txt").write_text("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(f).st_mode) == file_mode
    assert stat.S_IMODE(os.stat(d).st_mode) == dir_mode
    assert stat.S_IMODE((tmp_path / "result").stat().st_mode) == dir_mode
