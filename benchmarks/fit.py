"""Body fit (`phorhum fit`): seconds per photo, and accuracy on generated people (truth known).

    python benchmarks/fit.py [--data data/fitset] [--stride 1] [--json eval/fit/results.json]

The accuracy set is a test split with one view per subject (held-out HDRIs, unseen subjects):

    phorhum synth --out data/fitset --split test --count 60 --seed 3 --views-per-subject 1 --resolution 256

Prints Markdown tables (README "Body fit"): time per photo split into detection, landmarks
and fit (median of 3 runs per photo, in this process; torch on 1 thread), the whole
``phorhum fit`` process start to end (``--process-runs``), and MPJPE / PA-MPJPE (mm), body IoU
(as placed, depth-aligned, Procrustes-aligned), 2D keypoint error (px of the 512 crop), depth
error and facing accuracy per view class. Each picture is fitted as ``phorhum fit`` fits a photo
of a full-height person (``--matte detector``: landmarks on the crop as photographed, the
detector's segmentation as the silhouette); ``--matte none`` takes the landmark model's own.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PHOTOS = ["examples/pifu_ryota.png", "examples/skimage_camera.png"]


def process_table(runs: int) -> None:
    """``phorhum fit PHOTO`` as a user runs it, start to end (Python's start, torch's import, Anny's
    load, detection, landmarks, fit, files): median wall / user / system seconds of ``runs``
    whole processes per photo, with the detection and landmarks in their early torch-free
    process (``body.detection``, the default) and in-process (``PHORHUM_EARLY_DETECTION=0``),
    runs interleaved."""
    import os
    import resource
    import subprocess
    import tempfile

    from phorhum_cli.body.detection import ENV_SWITCH

    modes = {"early detection (default)": "1", "in-process detection": "0"}
    times: dict = {(p, m): [] for p in PHOTOS for m in modes}
    with tempfile.TemporaryDirectory(prefix="phorhum-fitbench-") as tmp:
        for _ in range(runs):
            for p in PHOTOS:
                for m, flag in modes.items():
                    before = resource.getrusage(resource.RUSAGE_CHILDREN)
                    t = time.perf_counter()
                    r = subprocess.run([sys.executable, "-m", "phorhum_cli", "fit", str(ROOT / p), "-o", tmp,
                                        "--overwrite"], capture_output=True, text=True,
                                       env={**os.environ, ENV_SWITCH: flag})
                    wall = time.perf_counter() - t
                    after = resource.getrusage(resource.RUSAGE_CHILDREN)
                    if r.returncode != 0:
                        raise SystemExit(f"phorhum fit {p} failed: {r.stderr.strip()[-500:]}")
                    times[(p, m)].append((wall, after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime))
    print(f"\n`phorhum fit PHOTO` start to end, whole process, median of {runs} (runs interleaved):\n")
    print("| photo | detection | wall s | user s | system s |")
    print("|---|---|---|---|---|")
    for p in PHOTOS:
        for m in modes:
            w, u, sy = (statistics.median(x[i] for x in times[(p, m)]) for i in range(3))
            print(f"| {Path(p).name} | {m} | {w:.2f} | {u:.2f} | {sy:.2f} |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", type=Path, default=ROOT / "data" / "fitset")
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None, help="also write per-example rows and the summary")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--matte", choices=("none", "detector"), default="detector",
                    help="the fit's silhouette: the landmark model's own segmentation, or the detector's "
                         "as phorhum fit / reconstruct use it for a full-height person")
    ap.add_argument("--no-timing", action="store_true", help="accuracy table only")
    ap.add_argument("--process-runs", type=int, default=3,
                    help="whole `phorhum fit` processes per photo and mode for the start-to-end table (0: none)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a FitConfig field for both tables (e.g. landmark_flip=true)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import dataclasses

    from phorhum_cli.body.fit import FitConfig

    over = {}
    for kv in args.set:
        k, v = kv.split("=", 1)
        kind = type(getattr(FitConfig, k))
        if kind is tuple:  # e.g. steps=10,30,20
            over[k] = tuple(type(x)(y) for x, y in zip(getattr(FitConfig, k), v.split(",")))
        else:
            over[k] = (v.lower() in ("1", "true", "yes")) if kind is bool else kind(v)
    cfg = dataclasses.replace(FitConfig(), **over)

    from phorhum_cli.body.evaluate import evaluate_dataset, summarise
    from phorhum_cli.body.model import get_body
    from phorhum_cli.body.photo import fit_photo
    from phorhum_cli.io.images import load_image

    t0 = time.perf_counter()
    body = get_body()
    print(f"Anny load: {time.perf_counter() - t0:.2f} s\n")
    print("| photo | detect s | landmarks s | fit s | total s | facing | keypoint residual px |")
    print("|---|---|---|---|---|---|---|")
    for p in [] if args.no_timing else PHOTOS:
        img = load_image(ROOT / p)
        runs = [fit_photo(img, p, cfg=cfg) for _ in range(3)]
        med = {k: statistics.median(r.seconds[k] for r in runs) for k in runs[0].seconds}
        f = runs[-1].fit
        print(f"| {Path(p).name} | {med['detect']:.2f} | {med['landmarks']:.2f} | {med['fit']:.2f} | "
              f"{sum(med.values()):.2f} | {f.facing} | {f.mean_residual_px:.1f} |")
    if not args.no_timing and args.process_runs > 0:
        process_table(args.process_runs)
    if not args.data.is_dir():
        print(f"\n(no accuracy table: {args.data} missing; see the docstring for the synth command)")
        return
    rows = evaluate_dataset(body, args.data, stride=args.stride, cfg=cfg, matte=args.matte)
    summ = summarise(rows)
    print("\n| view | n | MPJPE mm | PA-MPJPE mm | IoU | IoU depth-aligned | IoU Procrustes | 2D px | depth err m | facing right |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for cls, s in summ.items():
        print(f"| {cls} | {s['n'] - s['failed']}/{s['n']} | {s['mpjpe_mm']:.0f} | {s['pa_mpjpe_mm']:.0f} | {s['iou']:.2f} | "
              f"{s['iou_depth']:.2f} | {s['iou_pa']:.2f} | {s['kp2d_px']:.1f} | {s['depth_err_m']:.2f} | "
              f"{100 * s['facing_ok']:.0f} % |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"summary": summ, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
