"""`phorhum train` end to end on the tiny preset, resume through the CLI, and bad arguments."""
from __future__ import annotations

import csv
import os
import subprocess
import sys

from phorhum_cli.io.checkpoints import load_model

PHORHUM = [sys.executable, "-m", "phorhum_cli"]


def run(*args):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True, timeout=240,
                          env={**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"})


def test_train_command_runs_and_resumes(sphere_data, tmp_path):
    out = tmp_path / "run"
    r = run("train", "--data", sphere_data, "--out", out, "--config", "tiny", "--steps", "4",
            "--checkpoint-every", "2", "--val-every", "4", "--workers", "0", "--device", "cpu",
            "--model-set", "body_carve=0.05")
    assert r.returncode == 0, r.stderr
    assert "1 - SSIM" in r.stderr  # the log says which perceptual loss ran
    model = load_model(out / "last.safetensors")  # inference loads the trainer's weights
    assert model.cfg.name == "tiny" and model.cfg.body_carve == 0.05  # --model-set is saved
    assert (out / "val" / "step-0000004.png").is_file()
    # a second run into the same folder needs --resume; with it, the saved tiny config is kept
    r = run("train", "--data", sphere_data, "--out", out, "--steps", "6")
    assert r.returncode == 2 and "--resume" in r.stderr and "Traceback" not in r.stderr
    r = run("train", "--data", sphere_data, "--out", out, "--steps", "6", "--resume", "--workers", "0")
    assert r.returncode == 0, r.stderr
    with open(out / "log.csv") as fh:
        assert [int(row["step"]) for row in csv.DictReader(fh)] == [1, 2, 3, 4, 5, 6]


def test_train_command_rejects_bad_arguments(sphere_data, tmp_path):
    r = run("train", "--data", tmp_path, "--out", tmp_path / "x", "--config", "tiny")
    assert r.returncode == 2 and "dataset.json" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()  # no run folder (it held a config.json) for a run that never started
    r = run("train", "--data", sphere_data, "--out", tmp_path / "y", "--config", "huge")
    assert r.returncode == 2 and "preset" in r.stderr
    r = run("train", "--data", sphere_data, "--out", tmp_path / "z", "--config", "tiny", "--batch-size", "0")
    assert r.returncode == 2 and "batch_size" in r.stderr
    r = run("train", "--data", sphere_data, "--out", tmp_path / "v", "--config", "tiny", "--model-set", "body_carve=0.5")
    assert r.returncode == 2 and "body_carve" in r.stderr and "Traceback" not in r.stderr
    r = run("train", "--data", sphere_data, "--out", tmp_path / "u", "--config", "tiny", "--model-set", "widht=3")
    assert r.returncode == 2 and "--model-set" in r.stderr and "mlp_width" in r.stderr
    bad = tmp_path / "vgg.pth"
    bad.write_bytes(b"not weights")
    r = run("train", "--data", sphere_data, "--out", tmp_path / "w", "--config", "tiny", "--vgg-weights", bad)
    assert r.returncode == 2 and "safetensors" in r.stderr
    r = run("train", "--data", sphere_data, "--out", tmp_path / "t", "--config", "tiny", "--init", bad)
    assert r.returncode == 2 and "safetensors" in r.stderr and "Traceback" not in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["vgg.pth"]  # no run folder from any refused run
