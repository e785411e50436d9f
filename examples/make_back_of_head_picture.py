"""The back of the head before and after ``PhotoAlbedoConfig.back_of_head`` (README "Photo albedo").

Run: .venv/bin/python examples/make_back_of_head_picture.py OUT.png RESULT_DIR...
For each ``phorhum reconstruct`` folder a row: the front, then the left side, the back and the
right side with the rule off, and the same three with it on (the default), cropped to the head.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def head_views(result_dir: Path, size: int = 1024, crop: int = 260) -> np.ndarray:
    from PIL import Image

    from phorhum_cli.light.code import rotate_about_vertical
    from phorhum_cli.render.mesh_render import render_mesh
    from phorhum_cli.texture.photo_albedo import PhotoAlbedoConfig, photo_albedo_of_result

    s = np.load(result_dir / "surface.npz")
    v, f = s["vertices"].astype(np.float64), s["faces"]
    centre = 0.5 * (v.min(0) + v.max(0))
    tiles = []
    for share, angles in ((0.0, (0.0, 90.0, 180.0, 270.0)), (1.0, (90.0, 180.0, 270.0))):
        albedo = photo_albedo_of_result(result_dir, cfg=PhotoAlbedoConfig(back_of_head=share)).vertex_albedo()
        for ang in angles:
            img, mask = render_mesh(rotate_about_vertical(v, ang, centre), f, albedo, size, size)
            img[~mask] = 1.0
            rows = np.flatnonzero(mask.any(1))
            top = max(0, rows[0] - 20)
            cols = np.flatnonzero(mask[top:top + crop].any(0))
            mid = (cols[0] + cols[-1]) // 2
            tile = (np.clip(img, 0, 1) * 255).astype(np.uint8)[top:top + crop, max(0, mid - crop // 2):mid + crop // 2]
            tiles.append(np.asarray(Image.fromarray(tile).resize((crop, crop))))
    return np.concatenate(tiles, 1)


def main() -> None:
    from PIL import Image

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    Image.fromarray(np.concatenate([head_views(d) for d in dirs], 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
