"""The photo-albedo atlas of a reconstruction baked twice, its 10k-face mesh unwrapped by xatlas as
one mesh and as the 8 bands `phorhum reconstruct --texture` now uses (issue 17): front, side
and back with the atlas looked up per pixel, and the atlases. Prints each unwrap's time and how
far each bake lies from the photo albedo queried per pixel, front and back at 768² (8-bit
levels: mean, 99th and 99.9th percentile; a seam or a hole would show in the last two).

Run: .venv/bin/python examples/make_bake_bands_picture.py RESULT_DIR OUT.png
(RESULT_DIR: an untextured `phorhum reconstruct` folder; it is not modified.)
"""
from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np


def against_photo(bk, pa, size: int = 768) -> list[str]:
    """Front and back (camera frame) renders of a bake, the atlas sampled bilinearly per pixel,
    against the photo albedo ``pa`` at each pixel's surface point: 8-bit level differences."""
    import cv2

    from phorhum_cli.render.mesh_render import render_mesh

    out = []
    for side in ("front", "back"):
        v = bk.vertices.astype(np.float64)
        if side == "back":  # turned half around the vertical axis through the centre
            c = 0.5 * (v.min(0) + v.max(0))
            v = (v - c) * np.array([-1.0, 1.0, -1.0]) + c
        vals, m = render_mesh(v, bk.faces, np.concatenate([bk.uv, bk.vertices], 1), size, size)
        S = bk.texture.shape[0]
        mx = (vals[..., 0] * S - 0.5).astype(np.float32)
        my = ((1 - vals[..., 1]) * S - 0.5).astype(np.float32)
        baked = cv2.remap(bk.texture.astype(np.float32), mx, my, cv2.INTER_LINEAR)
        e = np.abs(baked[m] - pa(vals[m][:, 2:5])).max(1) * 255
        out.append(f"{side} {e.mean():.2f} / {np.percentile(e, 99):.1f} / {np.percentile(e, 99.9):.1f}")
    return out


def main() -> None:
    import cv2

    from phorhum_cli.avatar.render import render_view
    from phorhum_cli.io.images import save_png
    from phorhum_cli.texture import atlas as A
    from phorhum_cli.texture import bake as B
    from phorhum_cli.texture.photo_albedo import photo_albedo_of_result

    src, out = Path(sys.argv[1]), Path(sys.argv[2])
    record, surf = B.read_result_dir(src)
    pa = photo_albedo_of_result(src, surf)
    qs = B.photo_query_size(pa, 2048)
    tf = B.upright_transform(record["upright_offset"])
    rows, unwrap = [], B.unwrap
    try:
        for name, parts in (("one mesh", 1), ("8 bands", None)):
            B.unwrap = functools.partial(A.unwrap, parts=parts)
            t = time.perf_counter()
            bk = B.bake_albedo(surf["vertices"], surf["faces"], size=2048, albedo_fn=pa, normals=surf["normals"],
                               query_size=qs)
            v = tf(bk.vertices)
            ext = v.max(0) - v.min(0)
            views = [render_view(v, bk.faces, None, view, 512, ext, bk.uv, bk.texture).astype(np.float32)
                     for view in ("front", "side", "back")]
            dt = time.perf_counter() - t
            print(f"{name}: unwrap {bk.timings['unwrap_s']:.2f} s, raster {bk.timings['raster_s']:.2f} s, "
                  f"query {bk.timings['query_s']:.2f} s, whole bake {dt:.2f} s; baked vs per-pixel photo albedo: "
                  + "; ".join(against_photo(bk, pa)))
            atlas = cv2.resize(bk.texture, (512, 512), interpolation=cv2.INTER_AREA)
            row = np.concatenate(views + [(np.clip(atlas, 0, 1) * 255).astype(np.float32)], 1)
            cv2.putText(row, f"atlas of {name}", (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 2)
            rows.append(row)
    finally:
        B.unwrap = unwrap
    save_png(out, np.concatenate(rows, 0).astype(np.uint8))


if __name__ == "__main__":
    main()
