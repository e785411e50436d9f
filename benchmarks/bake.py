"""Bake at the steps of issue 17 on one reconstruction: CPU seconds per step and a picture.

    python benchmarks/bake.py RESULT_DIR [--picture examples/pictures/bake_speed.png]

RESULT_DIR: a `phorhum reconstruct` folder (surface.npz, input.png, body.json for a body-prior
network). Bakes its network albedo at 2048² twice: vertex clustering to 40k faces with texels
queried on a 1024² grid (the first settings), quadric decimation to 10k faces with a 512²
query grid unwrapped as one xatlas mesh (the second), and the same unwrapped as 8 bands that
xatlas segments in parallel (now); all with this tree's rasteriser. Prints, per variant, faces, texel queries,
the seconds of each step, user + system seconds of the whole bake, and how far front and back
renders of the textured mesh lie from renders of the full mesh's vertex albedo (8-bit levels:
mean, 99.9th percentile, max; a seam or hole would show in the last two). The picture: per row
front, back and the atlas.
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> None:
    import cv2
    import torch

    from phorhum_cli.body.field import body_sdf_of_result
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.io.images import load_image, save_png
    from phorhum_cli.io.memory import keep_freed_memory
    from phorhum_cli.render.mesh_render import render_mesh, turn_around
    from phorhum_cli.texture import atlas as A
    from phorhum_cli.texture import bake as B

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("result_dir", type=Path)
    ap.add_argument("--picture", type=Path, default=None)
    args = ap.parse_args()
    keep_freed_memory()
    R = args.result_dir
    model = load_model(None, torch.device("cpu")).eval()
    body = body_sdf_of_result(R) if model.cfg.prior == "body" else None
    fn = B.model_albedo_fn(model, load_image(R / "input.png"), "cpu", body)
    s = np.load(R / "surface.npz")
    # the network's vertex albedo: what the network bake below should reproduce (``albedo`` is
    # the photo albedo in results since issue 16)
    V, F, nrm = s["vertices"], s["faces"], s["normals"]
    alb = s["albedo_network"] if "albedo_network" in s.files else s["albedo"]
    centre = 0.5 * (V.min(0) + V.max(0))

    def cpu() -> float:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    def render_tex(bk, side):
        v = bk.vertices if side == "front" else turn_around(bk.vertices, centre)
        uv = np.concatenate([bk.uv, np.zeros((len(bk.uv), 1))], 1)
        img, m = render_mesh(v, bk.faces, uv, 512, 512)  # per pixel: the atlas position
        S = bk.texture.shape[0]
        mx = (img[..., 0] * S - 0.5).astype(np.float32)
        my = ((1 - img[..., 1]) * S - 0.5).astype(np.float32)
        out = cv2.remap(bk.texture.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out[~m] = 1.0
        return out, m

    ref = {}
    for side in ("front", "back"):
        img, m = render_mesh(V if side == "front" else turn_around(V, centre), F, alb, 512, 512)
        img[~m] = 1.0
        ref[side] = (img, m)
    import functools

    variants = {"first: clustering to 40k faces, 1024x1024 queries": (A.cluster_decimate, 40000, 1024, 1),
                "second: quadric to 10k faces, 512x512 queries": (A.quadric_decimate, 10000, 512, 1),
                "now: the same, unwrapped as 8 bands": (A.quadric_decimate, 10000, 512, None)}
    rows = []
    decimate, unwrap = B.quadric_decimate, B.unwrap
    try:
        for name, (dec, faces, qs, parts) in variants.items():
            B.quadric_decimate = dec  # what bake_albedo decimates with
            B.unwrap = functools.partial(A.unwrap, parts=parts)  # and unwraps with (None: the default bands)
            t, w = cpu(), time.perf_counter()
            bk = B.bake_albedo(V, F, size=2048, albedo_fn=fn, vertex_albedo=alb, normals=nrm, max_faces=faces,
                               query_size=qs)
            total, wall = cpu() - t, time.perf_counter() - w
            errs, pics = [], []
            for side in ("front", "back"):
                img, m = render_tex(bk, side)
                both = m & ref[side][1]
                e = np.abs(img[both] - ref[side][0][both]).max(1) * 255
                errs.append(f"{side} {e.mean():.2f} / {np.percentile(e, 99.9):.1f} / {e.max():.0f}")
                pics.append(img)
            tm = bk.timings
            print(f"- {name}: {tm['faces_out']:,} faces, {tm['texels_queried']:,} texel queries; seconds: decimate "
                  f"{tm['decimate_s']:.2f}, unwrap {tm['unwrap_s']:.2f}, raster {tm['raster_s']:.2f}, query "
                  f"{tm['query_s']:.2f}, dilate {tm['dilate_s']:.2f}; whole bake {wall:.2f} s wall, {total:.2f} s user + "
                  f"system; renders vs vertex albedo (levels, mean / p99.9 / max): {'; '.join(errs)}", flush=True)
            rows.append((name, np.concatenate(pics, 1), cv2.resize(bk.texture, (512, 512), interpolation=cv2.INTER_AREA)))
    finally:
        B.quadric_decimate, B.unwrap = decimate, unwrap
    if args.picture:
        pic = np.concatenate([np.concatenate([r[1], r[2]], 1) for r in rows], 0)
        for i, r in enumerate(rows):
            cv2.putText(pic, r[0], (10, 30 + 512 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 2)
        save_png(args.picture, np.clip(pic, 0, 1))


if __name__ == "__main__":
    main()
