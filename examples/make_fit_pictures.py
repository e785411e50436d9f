"""Pictures of `phorhum fit` results: for each result folder, the overlay and the fitted body seen
from the camera and from the side (turned 90 degrees about its vertical axis), one row each.

Run: .venv/bin/python examples/make_fit_pictures.py OUT.png RESULT_DIR...
     .venv/bin/python examples/make_fit_pictures.py --generated OUT.png DATASET INDEX...
(the second form fits generated examples and shows the true body beside each fit).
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


def fitted_examples(body, data: Path, indices: list[int], cfg=None):
    """Fit generated examples as photos are fitted: yields (example, fit, 384² overlay) per index."""
    import cv2

    from phorhum_cli.body.fit import FitConfig
    from phorhum_cli.body.photo import PhotoFit, fit_crop, overlay_image
    from phorhum_cli.synth.dataset import load_example

    files = sorted(data.glob("shard-*/ex-*.npz"))
    for i in indices:
        ex = load_example(files[i])
        img = cv2.resize(ex["image"], (512, 512))
        fit, lm, _ = fit_crop(body, img, cfg=cfg or FitConfig())
        yield ex, fit, cv2.resize(overlay_image(body, PhotoFit(fit, lm, img, {}, {})), (384, 384))


def generated(out: Path, data: Path, indices: list[int]) -> None:
    from PIL import Image

    from phorhum_cli.body.model import get_body
    from phorhum_cli.body.params import body_of_example

    body = get_body()
    rows = []
    for ex, fit, ov in fitted_examples(body, data, indices):
        t, f = side_views(body.mesh(body_of_example(ex["meta"])), body.faces), side_views(body.mesh(fit.params), body.faces)
        rows.append(np.concatenate([ov, t[0], f[0], t[1], f[1]], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    print(out)


def main() -> None:
    from PIL import Image

    from phorhum_cli.body import read_body
    from phorhum_cli.body.model import get_body

    if sys.argv[1] == "--generated":
        return generated(Path(sys.argv[2]), Path(sys.argv[3]), [int(a) for a in sys.argv[4:]])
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
