"""Pictures of `phorhum fit` results: for each result folder, the overlay and the fitted body seen
from the camera and from the side (turned 90 degrees about its vertical axis), one row each.

Run: .venv/bin/python examples/make_fit_pictures.py OUT.png RESULT_DIR...
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def side_views(vertices: np.ndarray, faces: np.ndarray, size: int = 384) -> list[np.ndarray]:
    from phorhum_cli.geometry.meshquery import MeshQuery  # noqa: F401  (warp init once)
    from phorhum_cli.light.code import rotate_about_vertical
    from phorhum_cli.render.mesh_render import normals_to_rgb, render_mesh
    from phorhum_cli.synth.garments import vertex_normals

    c = 0.5 * (vertices.min(0) + vertices.max(0))
    out = []
    for ang in (0.0, 90.0):
        v = rotate_about_vertical(vertices, ang, c).astype(np.float64)
        n = vertex_normals(v, faces)
        img, mask = render_mesh(v, faces, normals_to_rgb(n), size, size)
        img[~mask] = 1.0
        out.append((img * 255).astype(np.uint8))
    return out


def main() -> None:
    from PIL import Image

    from phorhum_cli.body import read_body
    from phorhum_cli.body.model import get_body

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    body = get_body()
    rows = []
    for d in dirs:
        params, _ = read_body(d / "body.json")
        v = body.mesh(params)
        ov = np.asarray(Image.open(d / "body_overlay.png").convert("RGB").resize((384, 384)))
        rows.append(np.concatenate([ov, *side_views(v, body.faces)], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
