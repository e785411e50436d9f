"""Front, side and back of reconstructions, to judge depth the way a user will: for each result
folder a row of the input crop and the mesh's normals seen from 0, 90, 180 and 270 degrees
(turned about its vertical axis through its centre), plus its albedo from the front.

Run: .venv/bin/python examples/make_views.py OUT.png RESULT_DIR...
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def views(vertices: np.ndarray, faces: np.ndarray, albedo: np.ndarray, size: int = 320) -> list[np.ndarray]:
    from phorhum_cli.light.code import rotate_about_vertical
    from phorhum_cli.render.mesh_render import normals_to_rgb, render_mesh
    from phorhum_cli.synth.garments import vertex_normals

    c = 0.5 * (vertices.min(0) + vertices.max(0))
    out = []
    for ang in (0.0, 90.0, 180.0, 270.0):
        v = rotate_about_vertical(vertices, ang, c).astype(np.float64)
        img, mask = render_mesh(v, faces, normals_to_rgb(vertex_normals(v, faces)), size, size)
        img[~mask] = 1.0
        out.append((img * 255).astype(np.uint8))
    img, mask = render_mesh(vertices.astype(np.float64), faces, albedo, size, size)
    img[~mask] = 1.0
    out.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
    return out


def main() -> None:
    from PIL import Image

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    rows = []
    for d in dirs:
        s = np.load(d / "surface.npz")
        crop = np.asarray(Image.open(d / "input.png").convert("RGB").resize((320, 320)))
        rows.append(np.concatenate([crop, *views(s["vertices"], s["faces"], s["albedo"])], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
