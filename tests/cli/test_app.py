"""The executable's entry point: a command that succeeded leaves without the interpreter's
teardown, with everything it wrote complete; failures and in-process use exit normally."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.cli.app import FAST_EXIT, main

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def test_console_script_is_run():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'phorhum = "phorhum_cli.cli.app:run"' in text
    assert "train" not in FAST_EXIT and "synth" not in FAST_EXIT and "reconstruct" in FAST_EXIT


def test_fast_exit_keeps_outputs_and_exit_codes(tmp_path):
    out = tmp_path / "light.json"
    r = subprocess.run([sys.executable, "-m", "phorhum_cli", "light", str(ROOT / "examples" / "opencv_building.jpg"),
                        "-o", str(out)], capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 0, r.stderr
    rec = json.loads(out.read_text())  # complete and closed before the process left
    assert rec["format"] == "phorhum-light/1" and len(rec["code"]) == 16
    bad = tmp_path / "not-an-image.jpg"
    bad.write_text("hello")
    r = subprocess.run([sys.executable, "-m", "phorhum_cli", "light", str(bad), "-o", str(tmp_path / "x.json")],
                       capture_output=True, text=True, env=ENV, timeout=300)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("error:") and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.json").exists()


def test_main_in_process_raises_system_exit(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["phorhum", "info", str(ROOT / "no-such.safetensors")])
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2


def _main_exit_code(monkeypatch, *argv: str) -> int:
    monkeypatch.setattr(sys, "argv", ["phorhum", *argv])
    with pytest.raises(SystemExit) as exc:
        main()
    return exc.value.code


def test_a_failed_command_leaves_no_empty_output_folder(monkeypatch, tmp_path, capsys):
    """`fit` creates its -o folder before it reads the photos: when a photo is not an image the
    command exits 2 with one line and the folders it created are gone; one the user had stays."""
    bad = tmp_path / "not-an-image.jpg"
    bad.write_text("hello")
    assert _main_exit_code(monkeypatch, "fit", str(bad), "-o", str(tmp_path / "new" / "deeper")) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "not a readable image" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "new").exists()
    (tmp_path / "mine").mkdir()
    assert _main_exit_code(monkeypatch, "fit", str(bad), "-o", str(tmp_path / "mine")) == 2
    assert (tmp_path / "mine").is_dir()


def test_bake_refuses_a_folder_that_is_no_result_and_an_out_inside_the_source(monkeypatch, tmp_path, capsys):
    """bake -o copies the result folder first: a folder that is not a result, or an -o inside the
    folder (which would copy it into itself until the path is too long), exit 2 before any copy."""
    src = tmp_path / "photos"
    src.mkdir()
    (src / "a.txt").write_text("not a result")
    assert _main_exit_code(monkeypatch, "bake", str(src), "-o", str(tmp_path / "baked")) == 2
    assert "not a phorhum result directory" in capsys.readouterr().err
    assert not (tmp_path / "baked").exists()
    (src / "result.json").write_text("{}")
    np.savez(src / "surface.npz", vertices=np.zeros((3, 3), np.float32), faces=np.zeros((1, 3), np.int64))
    assert _main_exit_code(monkeypatch, "bake", str(src), "-o", str(src / "baked")) == 2
    err = capsys.readouterr().err.strip()
    assert "inside" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in src.iterdir()) == ["a.txt", "result.json", "surface.npz"]
