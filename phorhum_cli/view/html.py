"""viewer.html: one self-contained page to orbit a reconstruction in a browser.

The page inlines three.js (``vendor/``, r147 classic scripts), the meshes as base64 GLB and
the input photo as a data: URL, so it opens from ``file://`` with no network.
"""
from __future__ import annotations

import base64
import html
import json
import logging
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from ..io.atomic import mkstemp
from ..errors import MeshError, OutputError
from .page import BACKGROUND, PAGE

log = logging.getLogger(__name__)

VIEWER_NAME = "viewer.html"
VENDOR_DIR = Path(__file__).with_name("vendor")
VENDOR_SCRIPTS = ("three.min.js", "GLTFLoader.js", "OrbitControls.js")
"""Inlined in this order: GLTFLoader and OrbitControls extend the global THREE."""
MESH_FORMATS = ("glb", "ply", "obj")
"""Order of preference when a result has a mesh in several formats."""
MODES = ("albedo", "shaded", "normals")
"""The page's toggles; the first is shown on load."""


@dataclass(frozen=True)
class ViewerMeshes:
    """The mesh files of a result folder that the page shows."""

    albedo: Path | None
    """Textured ``mesh_textured.glb`` when baked, else the vertex-coloured ``mesh_albedo.*``."""
    shaded: Path | None
    """Vertex-coloured ``mesh_shaded.*`` (albedo times the network's shading)."""


def find_meshes(result_dir: str | Path) -> ViewerMeshes:
    """Return the meshes of ``result_dir`` to show, or raise MeshError when it has none."""
    d = Path(result_dir)

    def first(*stems_exts: str) -> Path | None:
        for name in stems_exts:
            if (d / name).is_file():
                return d / name
        return None

    albedo = first("mesh_textured.glb", *(f"mesh_albedo.{f}" for f in MESH_FORMATS))
    shaded = first(*(f"mesh_shaded.{f}" for f in MESH_FORMATS))
    if albedo is None and shaded is None:
        raise MeshError(f"{d} has no mesh to show (mesh_textured.glb, mesh_albedo.* or mesh_shaded.*); "
                        "pass a result directory written by `phorhum reconstruct`")
    return ViewerMeshes(albedo=albedo, shaded=shaded)


def glb_bytes(path: Path) -> bytes:
    """Return ``path`` as GLB bytes: a .glb as it is (after a header check), .ply/.obj converted."""
    path = Path(path)
    if path.suffix.lower() == ".glb":
        data = path.read_bytes()
        # GLB header: magic "glTF", version 2, total length (little-endian uint32s)
        if len(data) < 12 or data[:4] != b"glTF" or struct.unpack_from("<I", data, 8)[0] != len(data):
            raise MeshError(f"{path} is not a complete GLB file; re-run `phorhum reconstruct` (or `phorhum bake`)")
        return data
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable mesh
        raise MeshError(f"{path} cannot be read ({exc.__class__.__name__}); re-run `phorhum reconstruct`") from None
    if len(getattr(mesh, "faces", ())) == 0:
        raise MeshError(f"{path} has no faces; re-run `phorhum reconstruct`")
    return mesh.export(file_type="glb")


def _read_record(result_dir: Path) -> dict:
    """result.json for the page's caption; a missing or broken one only loses the caption."""
    rj = result_dir / "result.json"
    try:
        record = json.loads(rj.read_text())
        return record if isinstance(record, dict) else {}
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        log.warning("view: %s does not parse (%s); the page shows no caption", rj, exc)
        return {}


def _caption(record: dict, meshes: ViewerMeshes) -> str:
    parts = []
    if record.get("image"):
        parts.append(f"photo: {record['image']}")
    stats = record.get("stats") or {}
    if stats.get("vertices") is not None and stats.get("faces") is not None:
        parts.append(f"{int(stats['vertices']):,} vertices, {int(stats['faces']):,} faces")
    if record.get("resolution"):
        parts.append(f"grid {int(record['resolution'])}³")
    shown = [p.name for p in (meshes.albedo, meshes.shaded) if p is not None]
    parts.append("meshes: " + ", ".join(shown))
    return "<br>".join(html.escape(p) for p in parts)


def _script(text: str) -> str:
    if "</script" in text.lower():  # would end the inline element early
        raise ValueError("inlined script contains '</script'")
    return f"<script>\n{text}\n</script>"


def build_page(result_dir: str | Path) -> str:
    """Return the viewer HTML of ``result_dir`` (a string of a few MB; see :func:`write_viewer`)."""
    d = Path(result_dir)
    meshes = find_meshes(d)
    blobs = []
    for key, path in (("albedo", meshes.albedo), ("shaded", meshes.shaded)):
        if path is not None:
            b64 = base64.b64encode(glb_bytes(path)).decode("ascii")
            blobs.append(f'<script type="application/octet-stream" id="mesh-{key}" '
                         f'data-file="{html.escape(path.name)}">{b64}</script>')
    photo = d / "input.png"
    if photo.is_file():
        src = "data:image/png;base64," + base64.b64encode(photo.read_bytes()).decode("ascii")
        photo_html = f'<img id="photo" alt="input photo" src="{src}">'
    else:
        photo_html = '<div id="photo" class="missing">no input.png in this result</div>'
    modes = "".join(f'<label><input type="radio" name="mode" value="{m}"{" checked" if i == 0 else ""}> {m}</label>'
                    for i, m in enumerate(MODES))
    vendor = "\n".join(_script((VENDOR_DIR / name).read_text(encoding="utf-8")) for name in VENDOR_SCRIPTS)
    fields = {"TITLE": html.escape(d.resolve().name), "BACKGROUND": BACKGROUND, "PHOTO": photo_html,
              "INFO": _caption(_read_record(d), meshes), "MODES": modes, "VENDOR": vendor,
              "MESHES": "\n".join(blobs)}
    # one pass over the template: inlined content is never scanned for placeholders
    return re.sub(r"@([A-Z]+)@", lambda m: fields[m.group(1)], PAGE)


def write_viewer(result_dir: str | Path, overwrite: bool = False) -> Path:
    """Write ``result_dir/viewer.html`` atomically and return its path.

    An existing viewer.html is kept (OutputError) unless ``overwrite``. The file gets the
    permissions of a normal new file (0o666 & ~umask), through io.atomic.mkstemp.
    """
    d = Path(result_dir)
    if not d.is_dir():
        what = "is not a directory" if d.exists() else "does not exist"
        raise MeshError(f"{d} {what}; pass a result directory written by `phorhum reconstruct`")
    target = d / VIEWER_NAME
    if (target.exists() or target.is_symlink()) and not overwrite:
        raise OutputError(f"{target} already exists; pass --overwrite to replace it")
    if target.is_dir():
        raise OutputError(f"{target} is a directory; remove it or rename it first")
    page = build_page(d).encode("utf-8")
    try:
        fd, tmp = mkstemp(prefix=f".{VIEWER_NAME}.", suffix=".tmp", dir=d)
    except OSError as exc:
        raise OutputError(f"cannot write into {d} ({exc.strerror}); check its permissions") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(page)
        if overwrite:
            os.replace(tmp, target)
        else:
            try:  # no-clobber: link fails if a viewer.html appeared meanwhile
                os.link(tmp, target)
            except FileExistsError:
                raise OutputError(f"{target} already exists; pass --overwrite to replace it") from None
            except OSError:  # a file system without hard links
                os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(f"cannot write {target} ({exc.strerror}); check free space and permissions") from None
    finally:
        if os.path.lexists(tmp):
            os.unlink(tmp)
    log.info("view: wrote %s (%.1f MB)", target, len(page) / 1e6)
    return target
