"""Greyscale photos before and after ``PhotoAlbedoConfig.greyscale_chroma`` (README "Photo albedo").

Run: .venv/bin/python examples/make_greyscale_picture.py OUT.png RESULT_DIR...
For each ``phorhum reconstruct`` folder of a greyscale photo a row: the input crop, then the
albedo from the front and the back with the rule off (the photo divided by the estimated light's
colour, the unseen side in the network's colours), and the same two with it on (the default).
Make a greyscale copy of a colour photo with e.g.
``.venv/bin/python -c "from PIL import Image; Image.open('examples/pifu_ryota.png').convert('L').save('grey.png')"``.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def row(result_dir: Path, size: int = 400, configs=None) -> np.ndarray:
    """The input crop, then per PhotoAlbedoConfig of ``configs`` (default: the greyscale rule off,
    then on) the albedo from the front and the back: (size, size * (1 + 2 len(configs)), 3) uint8."""
    from PIL import Image

    from phorhum_cli.light.code import rotate_about_vertical
    from phorhum_cli.render.mesh_render import render_mesh
    from phorhum_cli.texture.photo_albedo import PhotoAlbedoConfig, photo_albedo_of_result

    s = np.load(result_dir / "surface.npz")
    v, f = s["vertices"].astype(np.float64), s["faces"]
    centre = 0.5 * (v.min(0) + v.max(0))
    tiles = [np.asarray(Image.open(result_dir / "input.png").convert("RGB").resize((size, size)))]
    if configs is None:
        configs = (PhotoAlbedoConfig(greyscale_chroma=0.0), PhotoAlbedoConfig())
    for cfg in configs:
        albedo = photo_albedo_of_result(result_dir, cfg=cfg).vertex_albedo()
        for ang in (0.0, 180.0):
            img, mask = render_mesh(rotate_about_vertical(v, ang, centre), f, albedo, size, size)
            img[~mask] = 1.0
            tiles.append((np.clip(img, 0, 1) * 255).astype(np.uint8))
    return np.concatenate(tiles, 1)


def main() -> None:
    from PIL import Image

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    Image.fromarray(np.concatenate([row(d) for d in dirs], 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
