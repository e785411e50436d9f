"""Photo albedo vs network albedo on the generated test split (issue 16).

    .venv/bin/python benchmarks/albedo.py --data data/test --stride 5 --out eval/albedo

Reconstructs every ``stride``-th example once with the shipped model (the body fitted to the
picture, as ``reconstruct`` does), caches the reconstruction under ``OUT/cache/`` (re-runs only
re-score), and writes ``OUT/results.json``, ``OUT/results.md`` and ``OUT/pictures/<example>.png``
(input | true | network | photo; front row: seen pixels, back row: vertex albedo turned around).
"""
from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from phorhum_cli.body.params import body_of_example  # noqa: E402
from phorhum_cli.eval.albedo import albedo_sheet, reconstruct_example, score_albedo  # noqa: E402
from phorhum_cli.eval.runner import list_examples, load_example  # noqa: E402
from phorhum_cli.io.images import save_png  # noqa: E402
from phorhum_cli.pipeline import Reconstruction  # noqa: E402
from phorhum_cli.texture.photo_albedo import PhotoAlbedoConfig  # noqa: E402

KEYS = ("front_psnr", "front_ssim", "back_psnr", "back_ssim", "back_inter_psnr", "front_union_psnr")
SOURCES = ("network", "photo", "truelight", "formula")
LABELS = {"network": "network", "photo": "**photo**", "truelight": "photo, true light (diagnostic)",
          "formula": "I / s, true light and true normals (diagnostic)"}


def cached_reconstruction(path: Path, make) -> Reconstruction:
    if path.exists():
        with np.load(path) as z:
            return Reconstruction(vertices=z["vertices"], faces=z["faces"].astype(np.int64), albedo=z["albedo"],
                                  normals=z["normals"], shading=z["shading"], shaded=z["shaded"], code=z["code"],
                                  image=z["image"], timings=json.loads(str(z["timings"])))
    rec = make()
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, vertices=rec.vertices, faces=rec.faces.astype(np.int32), albedo=rec.albedo, normals=rec.normals,
             shading=rec.shading, shaded=rec.shaded, code=rec.code, image=rec.image,
             timings=np.array(json.dumps(rec.timings)))
    return rec


def cached_canonical(path: Path, ex, rec, how: str) -> np.ndarray | None:
    """The body's rest-pose coordinates at ``rec``'s vertices (the body fitted to the picture,
    or the true one), cached like the reconstruction; None where no body is found (the
    body-free fallback, as ``reconstruct``)."""
    from phorhum_cli.errors import NoPersonError
    from phorhum_cli.eval.runner import example_body

    if path.exists():
        can = np.load(path)
        return None if can.size == 0 else can
    try:
        can = example_body(ex, how).rest_coordinates(rec.vertices)
    except NoPersonError:
        can = np.zeros((0, 3), np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, can)
    return None if can.size == 0 else can


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="data/test")
    ap.add_argument("--stride", type=int, default=5)
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--body", default="fit", choices=("fit", "true"))
    ap.add_argument("--silhouette", action="store_true",
                    help="reconstruct inside the true mask's cone, inflated to its outline (reconstruct's default for photos)")
    ap.add_argument("--out", default="eval/albedo")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a PhotoAlbedoConfig field (tuning)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)

    import torch

    from phorhum_cli.io.checkpoints import DEFAULT_WEIGHTS, load_model

    torch.set_num_threads(1)
    over = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        kind = type(getattr(PhotoAlbedoConfig, k))
        if kind is bool:  # bool("False") is True
            if v.strip().lower() not in ("true", "false", "1", "0"):
                sys.exit(f"--set {k}={v}: give true or false")
            over[k] = v.strip().lower() in ("true", "1")
        else:
            over[k] = kind(v)
    cfg = PhotoAlbedoConfig(**over)
    files = list_examples(args.data)[::args.stride][:args.limit]
    model = load_model(args.checkpoint, "cpu")
    out = Path(args.out)
    (out / "pictures").mkdir(parents=True, exist_ok=True)
    rows = []
    for i, f in enumerate(files):
        ex = load_example(f)
        t = time.perf_counter()
        tag = "-silhouette" if args.silhouette else ""
        rec = cached_reconstruction(out / "cache" / f"{ex.name}-r{args.resolution}-{args.body}{tag}.npz",
                                    lambda: reconstruct_example(model, ex, args.resolution, args.body,
                                                                silhouette=args.silhouette))
        t_rec = time.perf_counter() - t
        t = time.perf_counter()
        with np.load(f) as z:
            sh9 = z["sh9"] if "sh9" in z.files else None
        # the facing that tells the back of the head from the face: the true body's (the fitter
        # finds the facing of all 60 fit-set people; the cached reconstructions keep no fit)
        forward = body_of_example(ex.meta).forward if "body" in ex.meta or "pose" in ex.meta else None
        row, pics = score_albedo(rec, ex, cfg, true_sh9=sh9, forward=forward,
                                 body_canonical=cached_canonical(out / "cache" / f"{ex.name}-canonical-{args.body}.npy",
                                                                 ex, rec, args.body))
        row["score_s"] = time.perf_counter() - t
        row["reconstruct_s"] = t_rec
        rows.append(row)
        if pics:
            save_png(out / "pictures" / f"{ex.name}.png", albedo_sheet(pics))
        print(f"[{i + 1}/{len(files)}] {ex.name}: front psnr network {row.get('network_front_psnr', math.nan):.2f} "
              f"photo {row.get('photo_front_psnr', math.nan):.2f}  ssim {row.get('network_front_ssim', math.nan):.3f} / "
              f"{row.get('photo_front_ssim', math.nan):.3f}  back psnr {row.get('network_back_psnr', math.nan):.2f} / "
              f"{row.get('photo_back_psnr', math.nan):.2f}  ({t_rec:.0f} s + {row['score_s']:.1f} s)", flush=True)
    mean = {}
    for src in SOURCES:
        for k in KEYS:
            vals = [r[f"{src}_{k}"] for r in rows if f"{src}_{k}" in r and np.isfinite(r[f"{src}_{k}"])]
            mean[f"{src}_{k}"] = float(np.mean(vals)) if vals else None
    for src in ("network", "photo"):
        vals = [r[f"{src}_front_bestgain_psnr"] for r in rows if f"{src}_front_bestgain_psnr" in r]
        mean[f"{src}_front_bestgain_psnr"] = float(np.mean(vals)) if vals else None
    mean["photo_weight_mean"] = float(np.mean([r["photo_weight_mean"] for r in rows if "photo_weight_mean" in r]))
    ck = args.checkpoint or str(DEFAULT_WEIGHTS.relative_to(Path(__file__).resolve().parents[1]))
    record = {"format": "phorhum-albedo-eval/1", "data": args.data, "stride": args.stride, "examples": len(rows),
              "checkpoint": ck, "resolution": args.resolution, "body": args.body, "config": cfg.__dict__,
              "mean": mean, "rows": rows,
              "notes": {"front_*": "seen pixels (camera ray hits the reconstruction, inside the true mask), "
                                   "albedo queried per pixel, against albedo_front",
                        "back_*": "vertex albedo of both meshes turned 180 degrees, union of the masks (runner convention)",
                        "back_inter_psnr": "the same renders, only where both meshes are seen (the unseen side's colour)",
                        "*_front_bestgain_psnr": "diagnostic: front (seen) after the one brightness gain that fits best",
                        "front_union_psnr": "vertex albedo render, union of the masks (runner's albedo_psnr)",
                        "truelight_*": "diagnostic: photo albedo with the true light's shading at the reconstructed normals",
                        "formula_*": "diagnostic: I / s with the true light at the true normals (the de-lighting formula alone)"}}
    (out / "results.json").write_text(json.dumps(record, indent=1, default=float))
    lines = [f"# Albedo: photo vs network ({len(rows)} examples of {args.data}, stride {args.stride}, "
             f"{Path(ck).name}, body {args.body}{', silhouette bound' if args.silhouette else ''})", "",
             "| albedo | front PSNR (seen) | front SSIM (seen) | back PSNR | back SSIM | back PSNR (both seen) | front PSNR (union, vertex) |",
             "|---|---|---|---|---|---|---|"]
    for src in SOURCES:
        vals = [mean[f"{src}_{k}"] for k in KEYS]
        lines.append(f"| {LABELS[src]} | " + " | ".join("–" if v is None else f"{v:.3f}" if "ssim" in k else f"{v:.2f}"
                                                for k, v in zip(KEYS, vals)) + " |")
    best = {s: mean[f"{s}_front_bestgain_psnr"] for s in ("network", "photo")}
    lines += ["", "Front (seen) after the one brightness gain that fits each example best (diagnostic: the "
              "albedo-times-light scale one photo cannot fix): "
              + ", ".join(f"{s} " + ("–" if v is None else f"{v:.2f} dB") for s, v in best.items()) + "."]
    lines += ["", "| example | net front | photo front | net SSIM | photo SSIM | net back | photo back |",
              "|---|---|---|---|---|---|---|"]
    for r in rows:
        if "photo_front_psnr" in r:
            lines.append(f"| {r['example']} | {r['network_front_psnr']:.2f} | {r['photo_front_psnr']:.2f} | "
                         f"{r['network_front_ssim']:.3f} | {r['photo_front_ssim']:.3f} | {r['network_back_psnr']:.2f} | "
                         f"{r['photo_back_psnr']:.2f} |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[:8]))


if __name__ == "__main__":
    main()
