"""The executable's entry point: a command that succeeded leaves without the interpreter's
teardown, with everything it wrote complete; failures and in-process use exit normally."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
