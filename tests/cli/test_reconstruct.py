"""`phorhum reconstruct` end to end with a tiny checkpoint, and every bad input."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

PHORHUM = [sys.executable, "-m", "phorhum_cli"]


def run(*args, cwd=None):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def test_help_lists_reconstruct():
    r = run("--help")
    assert r.returncode == 0 and "reconstruct" in r.stdout
    r = run("reconstruct", "--help")
    assert r.returncode == 0
    for opt in ("--out", "--resolution", "--checkpoint", "--device", "--format", "--no-detect", "--texture"):
        assert opt in r.stdout


@pytest.mark.parametrize("fmt", ["glb", "ply"])
def test_reconstruct_writes_readable_files(tmp_path, tiny_checkpoint, person_image, fmt):
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path, "-r", "64", "-f", fmt)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "person"
    rec = json.loads((out / "result.json").read_text())
    assert rec["format"] == "phorhum-result/1"
    for name in ("mesh_albedo", "mesh_shaded"):
        m = trimesh.load(out / rec["files"][name], force="mesh")
        assert len(m.vertices) > 100 and len(m.faces) > 100
        assert m.visual.kind == "vertex"
    light = json.loads((out / "light.json").read_text())
    assert len(light["code"]) == 16
    for side in ("front", "back"):
        for kind in ("normals", "albedo", "shaded"):
            from PIL import Image

            assert Image.open(out / f"preview_{side}_{kind}.png").size == (512, 512)
    s = np.load(out / "surface.npz")
    assert s["vertices"].shape[1] == 3 and s["code"].shape == (16,)
    from phorhum_cli.model.fields import bf16_native

    assert rec["stats"]["precision"] == ("bf16" if bf16_native() else "fp32")  # --precision auto
    # no temporary leftovers beside the result
    assert sorted(p.name for p in tmp_path.iterdir()) == ["person"]
    # the whole output path on a line of its own (the 80-column table cuts it short)
    assert f"result: {out}" in r.stderr.splitlines()


def test_existing_result_is_not_overwritten(tmp_path, tiny_checkpoint, person_image):
    (tmp_path / "person").mkdir()
    (tmp_path / "person" / "mine.txt").write_text("keep me")
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path, "-r", "32")
    assert r.returncode == 2 and "--overwrite" in r.stderr
    assert (tmp_path / "person" / "mine.txt").read_text() == "keep me"


def _bad(tmp_path, tiny_checkpoint, image, words, out=None):
    out = out or (tmp_path / "out")
    r = run("reconstruct", image, "-c", tiny_checkpoint, "--no-detect", "-o", out, "-r", "32")
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1, r.stderr
    assert any(w in lines[0] for w in words), lines[0]
    if Path(out).is_dir():
        assert not any(Path(out).iterdir()), list(Path(out).iterdir())
    return lines[0]


def test_not_an_image(tmp_path, tiny_checkpoint):
    p = tmp_path / "notes.jpg"
    p.write_text("this is text")
    _bad(tmp_path, tiny_checkpoint, p, ["not a readable image"])


def test_empty_file(tmp_path, tiny_checkpoint):
    p = tmp_path / "empty.png"
    p.write_bytes(b"")
    _bad(tmp_path, tiny_checkpoint, p, ["empty"])


def test_truncated_png(tmp_path, tiny_checkpoint, person_image):
    p = tmp_path / "trunc.png"
    data = person_image.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    _bad(tmp_path, tiny_checkpoint, p, ["not a readable image"])


def test_one_pixel_image(tmp_path, tiny_checkpoint):
    from PIL import Image

    p = tmp_path / "dot.png"
    Image.new("RGB", (1, 1)).save(p)
    _bad(tmp_path, tiny_checkpoint, p, ["1x1"])


def test_decompression_bomb_header(tmp_path, tiny_checkpoint):
    import struct
    import zlib

    # A PNG header declaring 100000 x 100000 pixels with a tiny body.
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", 100000, 100000, 8, 2, 0, 0, 0)
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 100)) + chunk(b"IEND", b"")
    p = tmp_path / "bomb.png"
    p.write_bytes(png)
    _bad(tmp_path, tiny_checkpoint, p, ["limit", "absurd"])


def test_directory_as_image(tmp_path, tiny_checkpoint):
    d = tmp_path / "adir"
    d.mkdir()
    _bad(tmp_path, tiny_checkpoint, d, ["directory"])


def test_missing_image(tmp_path, tiny_checkpoint):
    _bad(tmp_path, tiny_checkpoint, tmp_path / "nope.png", ["no such file"])


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere; covered by the file-as-dir case")
def test_unwritable_out(tmp_path, tiny_checkpoint, person_image):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    _bad(tmp_path, tiny_checkpoint, person_image, ["cannot write"], out=ro)


def test_out_is_a_file(tmp_path, tiny_checkpoint, person_image):
    f = tmp_path / "file.txt"
    f.write_text("x")
    _bad(tmp_path, tiny_checkpoint, person_image, ["not a directory"], out=f)


def test_out_under_a_file_is_unwritable(tmp_path, tiny_checkpoint, person_image):
    f = tmp_path / "file.txt"
    f.write_text("x")
    _bad(tmp_path, tiny_checkpoint, person_image, ["cannot write"], out=f / "sub")


def test_corrupt_checkpoint(tmp_path, person_image):
    p = tmp_path / "bad.safetensors"
    p.write_bytes(b"\x00" * 64)
    r = run("reconstruct", person_image, "-c", p, "-o", tmp_path / "o")
    assert r.returncode == 2 and str(p) in r.stderr and "Traceback" not in r.stderr


def test_bad_format_and_resolution(tmp_path, tiny_checkpoint, person_image):
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path / "o", "-f", "fbx")
    assert r.returncode == 2 and "fbx" in r.stderr
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path / "o", "-r", "100")
    assert r.returncode == 2 and "power of two" in r.stderr
    r = run("reconstruct", person_image, "-c", tiny_checkpoint, "--no-detect", "-o", tmp_path / "o", "--precision", "fp16")
    assert r.returncode == 2 and "fp16" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
