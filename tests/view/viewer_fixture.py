"""Result folders for the viewer (analytic meshes with known colours) and the Chromium set-up."""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

ALBEDO_RGB = (200, 40, 40)
"""Vertex albedo of the analytic person: what the albedo mode must show, unlit."""
SHADED_RGB = (90, 20, 110)
"""Vertex colour of mesh_shaded.glb."""
TEXTURE_LEFT, TEXTURE_RIGHT = (40, 180, 60), (40, 60, 200)
"""The texture's two halves (u < 0.5, u >= 0.5): green on the left of the front view (x < 0)."""

CHROMIUM, CHROMEDRIVER = "chromium", "chromedriver"
CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage",  # containers often have a tiny /dev/shm
                # WebGL without a GPU: ANGLE over SwiftShader (software Vulkan)
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = (1000, 600)


def capsule_person():
    """A 1.7 m upright capsule standing on y = 0 (Y-up, like the exported meshes)."""
    import trimesh

    m = trimesh.creation.capsule(height=1.2, radius=0.25, count=[24, 24])  # axis z, centred
    v = m.vertices[:, [0, 2, 1]] * np.array([1.0, 1.0, -1.0])  # z-axis -> y-axis, winding kept
    v[:, 1] -= v[:, 1].min()
    return v.astype(np.float32), m.faces.astype(np.int64)


def write_photo(path: Path) -> None:
    from PIL import Image, ImageDraw

    im = Image.new("RGB", (64, 64), (255, 255, 255))
    ImageDraw.Draw(im).rectangle((24, 8, 40, 56), fill=ALBEDO_RGB)
    im.save(path)


def make_vertex_result(root: Path, fmt: str = "glb") -> Path:
    """A result folder like `phorhum reconstruct` writes: vertex-coloured albedo and shaded meshes."""
    from phorhum_cli.io.meshes import write_mesh

    d = root / "capsule"
    d.mkdir()
    v, f = capsule_person()
    write_mesh(d / f"mesh_albedo.{fmt}", v, f, np.tile(np.array(ALBEDO_RGB, np.uint8), (len(v), 1)))
    write_mesh(d / f"mesh_shaded.{fmt}", v, f, np.tile(np.array(SHADED_RGB, np.uint8), (len(v), 1)))
    write_photo(d / "input.png")
    (d / "result.json").write_text(json.dumps({
        "format": "phorhum-result/1", "image": "capsule.png", "resolution": 64,
        "files": {"input": "input.png", "mesh_albedo": f"mesh_albedo.{fmt}", "mesh_shaded": f"mesh_shaded.{fmt}"},
        "stats": {"vertices": len(v), "faces": len(f)}}))
    return d


def make_textured_result(root: Path) -> Path:
    """A baked result with only mesh_textured.glb (UV atlas, PBR base-colour texture)."""
    import trimesh
    from PIL import Image

    d = root / "textured"
    d.mkdir()
    v, f = capsule_person()
    uv = np.stack([(v[:, 0] - v[:, 0].min()) / np.ptp(v[:, 0]), v[:, 1] / v[:, 1].max()], axis=1)
    tex = np.zeros((64, 64, 3), np.uint8)
    tex[:, :32], tex[:, 32:] = TEXTURE_LEFT, TEXTURE_RIGHT
    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(tex), metallicFactor=0.0,
                                              roughnessFactor=1.0)
    mesh = trimesh.Trimesh(v, f, visual=trimesh.visual.TextureVisuals(uv=uv, material=mat), process=False)
    (d / "mesh_textured.glb").write_bytes(mesh.export(file_type="glb"))
    write_photo(d / "input.png")
    return d


def screenshot(drv) -> np.ndarray:
    """The viewport as (H, W, 3) uint8."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(drv.get_screenshot_as_png())).convert("RGB"))
