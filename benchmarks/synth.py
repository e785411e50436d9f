"""Benchmark of ``phorhum synth``: seconds per example split by stage, at 256^2 and 512^2.

Run: ANNY_CACHE_DIR=~/.cache/anny .venv/bin/python benchmarks/synth.py [--count N]
One process, torch on one thread; Embree may use a second thread for ray casting.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=6)
    ap.add_argument("--hdri-dir", type=Path, default=None,
                    help="environment maps (default: the set shipped in the package)")
    args = ap.parse_args()
    from phorhum_cli.synth.config import SynthConfig
    from phorhum_cli.synth.example import Lights, Timer, make_example
    from phorhum_cli.synth.generate import write_npz
    from phorhum_cli.synth.subject import Rig

    t0 = time.perf_counter()
    rig = Rig()
    print(f"Anny rig load: {time.perf_counter() - t0:.2f} s")
    rows = []
    for res in (256, 512):
        extra = {} if args.hdri_dir is None else {"hdri_dir": args.hdri_dir}
        cfg = SynthConfig(resolution=res, seed=123, **extra)
        lights = Lights(cfg)
        make_example(cfg, rig, lights, 0)  # warm-up: kernels, HDRI loads
        timer = Timer()
        t0 = time.perf_counter()
        sizes = []
        for i in range(1, args.count + 1):
            ex = make_example(cfg, rig, lights, i, timer=timer)
            tw = time.perf_counter()
            p = Path(f"/tmp/phorhum_bench_{res}.npz")
            write_npz(p, ex)
            sizes.append(p.stat().st_size)
            timer.add("write", time.perf_counter() - tw)
        total = time.perf_counter() - t0
        rows.append((res, {k: v / args.count for k, v in timer.t.items()}, total / args.count, np.mean(sizes)))
    stages = ["subject", "raycast", "shading", "sampling", "write"]
    print(f"{'res':>5} " + " ".join(f"{s:>9}" for s in stages) + f" {'total s':>8} {'ex/s':>6} {'MB/ex':>6}")
    for res, t, tot, size in rows:
        print(f"{res:>5} " + " ".join(f"{t.get(s, 0):9.3f}" for s in stages) + f" {tot:8.3f} {1 / tot:6.2f} {size / 1e6:6.2f}")


if __name__ == "__main__":
    main()
