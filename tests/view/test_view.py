"""`phorhum view`: what viewer.html holds, where it goes, and every refusal (exit 2, nothing written)."""
from __future__ import annotations

import base64
import io
import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from viewer_fixture import make_textured_result, make_vertex_result  # noqa: E402

from phorhum_cli.view import VIEWER_NAME, write_viewer  # noqa: E402
from phorhum_cli.view.html import VENDOR_DIR, VENDOR_SCRIPTS  # noqa: E402

PHORHUM = [sys.executable, "-m", "phorhum_cli"]


def run(*args):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


def listing(d: Path) -> dict:
    """name -> bytes (files) or a nested listing (folders): to compare a tree before and after."""
    return {p.name: listing(p) if p.is_dir() else p.read_bytes() for p in sorted(Path(d).iterdir())}


def embedded(page: str) -> dict[str, bytes]:
    """id -> decoded bytes of the page's base64 <script type="application/octet-stream"> blocks."""
    blocks = re.findall(r'<script type="application/octet-stream" id="([\w-]+)"[^>]*>([^<]*)</script>', page)
    return {k: base64.b64decode(v) for k, v in blocks}


def glb_json(data: bytes) -> dict:
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    chunk_len, chunk_type = struct.unpack_from("<I4s", data, 12)
    assert chunk_type == b"JSON"
    return json.loads(data[20:20 + chunk_len])


@pytest.fixture()
def result(tmp_path):
    return make_vertex_result(tmp_path)


def test_help_lists_view():
    r = run("--help")
    assert r.returncode == 0 and "view" in r.stdout
    r = run("view", "--help")
    assert r.returncode == 0 and "--overwrite" in r.stdout


def test_view_writes_one_self_contained_file(result):
    before = listing(result)
    r = run("view", result)
    assert r.returncode == 0, r.stderr
    after = listing(result)
    assert sorted(after) == sorted([*before, VIEWER_NAME])  # one new file, no temporary left over
    assert all(after[k] == before[k] for k in before)
    page = (result / VIEWER_NAME).read_text(encoding="utf-8")
    # the meshes byte for byte, and the photo
    blobs = embedded(page)
    assert blobs == {"mesh-albedo": (result / "mesh_albedo.glb").read_bytes(),
                     "mesh-shaded": (result / "mesh_shaded.glb").read_bytes()}
    photo = base64.b64encode((result / "input.png").read_bytes()).decode()
    assert page.count(f'src="data:image/png;base64,{photo}"') == 1
    # three.js inlined whole, in load order
    at = [page.index((VENDOR_DIR / name).read_text(encoding="utf-8")) for name in VENDOR_SCRIPTS]
    assert at == sorted(at) and at[0] > 0
    for name in ("albedo", "shaded", "normals"):
        assert f'value="{name}"' in page
    stats = json.loads((result / "result.json").read_text())["stats"]  # the caption
    assert f"{stats['vertices']:,} vertices, {stats['faces']:,} faces" in page


def test_page_makes_no_network_reference(result):
    page = (write_viewer(result)).read_text(encoding="utf-8")
    # nothing that a browser would fetch: no external script/style/image/font/import/fetch
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert not re.search(r"<link\b", page, re.I)
    assert not re.search(r"""\b(?:src|href|srcset|action|poster)\s*=\s*["']?\s*(?:https?:)?//""", page, re.I)
    assert not re.search(r"""url\(\s*["']?\s*(?:https?:)?//""", page, re.I)
    assert not re.search(r"""\b(?:fetch|import|importScripts)\s*\(\s*["'`]\s*(?:https?:)?//""", page, re.I)
    assert not re.search(r"""\bfrom\s*["'`](?:https?:)?//""", page)
    assert all(src.startswith("data:") for src in re.findall(r'<img[^>]*\bsrc="([^"]*)"', page))
    # the embedded GLBs carry their buffers and images inside (no "uri")
    for data in embedded(page).values():
        gltf = glb_json(data)
        assert all("uri" not in b for b in gltf.get("buffers", []) + gltf.get("images", []))


def test_textured_result_shows_the_atlas(tmp_path):
    d = make_textured_result(tmp_path)
    page = write_viewer(d).read_text(encoding="utf-8")
    blobs = embedded(page)
    assert set(blobs) == {"mesh-albedo"} and blobs["mesh-albedo"] == (d / "mesh_textured.glb").read_bytes()
    gltf = glb_json(blobs["mesh-albedo"])
    assert len(gltf["images"]) == 1 and gltf["images"][0]["mimeType"] == "image/png"


def test_ply_meshes_are_converted_to_glb(tmp_path):
    import trimesh

    d = make_vertex_result(tmp_path, fmt="ply")
    blobs = embedded(write_viewer(d).read_text(encoding="utf-8"))
    assert set(blobs) == {"mesh-albedo", "mesh-shaded"}
    ref = trimesh.load(d / "mesh_albedo.ply", force="mesh", process=False)
    glb_json(blobs["mesh-albedo"])
    m = trimesh.load(io.BytesIO(blobs["mesh-albedo"]), file_type="glb", force="mesh", process=False)
    assert len(m.vertices) == len(ref.vertices) and len(m.faces) == len(ref.faces)
    np.testing.assert_array_equal(m.visual.vertex_colors[:, :3], ref.visual.vertex_colors[:, :3])


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_viewer_gets_umask_permissions(result, mask, mode):
    old = os.umask(mask)
    try:
        path = write_viewer(result)
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode


def test_existing_viewer_is_kept_without_overwrite(result):
    (result / VIEWER_NAME).write_text("my notes")
    before = listing(result)
    r = run("view", result)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--overwrite" in lines[0] and "Traceback" not in r.stderr
    assert listing(result) == before
    r = run("view", result, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert (result / VIEWER_NAME).read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert sorted(listing(result)) == sorted(before)


def _refused(target: Path, words: list[str]) -> str:
    parent = target.parent
    before = listing(parent)
    r = run("view", target)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    assert all(w in lines[0] for w in words), lines[0]
    assert listing(parent) == before
    return lines[0]


def test_missing_directory(tmp_path):
    _refused(tmp_path / "nope", ["does not exist", "phorhum reconstruct"])
    assert not (tmp_path / "nope").exists()


def test_file_instead_of_directory(tmp_path):
    (tmp_path / "mesh_albedo.glb").write_bytes(b"x")
    _refused(tmp_path / "mesh_albedo.glb", ["is not a directory"])


def test_directory_without_mesh(tmp_path):
    d = tmp_path / "empty"
    d.mkdir()
    (d / "input.png").write_bytes(b"\x89PNG")
    (d / "result.json").write_text("{}")
    _refused(d / "x", ["does not exist"])
    line = _refused(d, ["has no mesh"])
    assert "mesh_albedo" in line
    assert sorted(p.name for p in d.iterdir()) == ["input.png", "result.json"]


def test_truncated_glb(result):
    data = (result / "mesh_albedo.glb").read_bytes()
    (result / "mesh_albedo.glb").write_bytes(data[: len(data) // 2])
    _refused(result, ["mesh_albedo.glb", "not a complete GLB"])
    assert not (result / VIEWER_NAME).exists()


def test_broken_result_json_only_loses_the_caption(result):
    (result / "result.json").write_text("{not json")
    page = write_viewer(result).read_text(encoding="utf-8")
    caption = re.search(r"<aside>.*?<p>(.*?)</p>", page, re.S).group(1)
    assert caption == "meshes: mesh_albedo.glb, mesh_shaded.glb"
    assert set(embedded(page)) == {"mesh-albedo", "mesh-shaded"}
