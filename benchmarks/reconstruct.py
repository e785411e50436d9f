"""Reconstruction cost on this CPU, random weights: prints a Markdown table (see README).

For each preset: parameter count, feature extraction (U-Net) time, one 64^3 SDF batch,
the octree at 256^3 / 512^3 (time and queries, also as % of the dense grid) on the surface of
an analytic capsule person (so the query pattern is a person's, whatever the random weights),
colour query at the vertices, and SDF-query GFLOP/s beside this CPU's fp32 matmul peak
measured in the same run, with the share of query time spent in feature sampling.

    python benchmarks/reconstruct.py [--presets small,paper] [--full]

Without --full, octree times for `paper` are extrapolated from the measured per-query cost
(marked ~); the query counts are always measured.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "geometry"))

from phorhum_cli.config import MeshConfig, ModelConfig  # noqa: E402
from phorhum_cli.geometry.octree import extract_mesh  # noqa: E402
from phorhum_cli.model.phorhum import build_model, count_parameters  # noqa: E402
from test_octree import person  # noqa: E402  (the analytic capsule person)


def matmul_peak(n: int = 2048, reps: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    a @ b
    t = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n ** 3 * reps / (time.perf_counter() - t) / 1e9


def mlp_flops_per_point(cfg: ModelConfig) -> float:
    d_in = cfg.feature_dim + 3 + 6 * cfg.pe_freqs
    macs, d = 0, d_in
    for i in range(cfg.mlp_depth):
        if i == cfg.mlp_depth // 2:
            d += d_in
        macs += d * cfg.mlp_width
        d = cfg.mlp_width
    macs += d * 4
    return 2.0 * macs


def bench(preset: str, full: bool) -> dict:
    cfg = ModelConfig.preset(preset)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    row = {"preset": preset, "params_M": count_parameters(model) / 1e6, "input": cfg.image_size}
    x = torch.rand(1, 3, cfg.image_size, cfg.image_size)
    with torch.no_grad():
        model.encode(x)
        t = time.perf_counter()
        enc = model.encode(x)
        row["encode_s"] = time.perf_counter() - t
        # one 64^3 batch, split into feature sampling and MLP
        n = 64 ** 3
        pts = (torch.rand(1, n, 3) - 0.5) * 2 + torch.tensor([0, 0, 2.8])
        t = time.perf_counter()
        model.sample_features(enc, pts)
        t_feat = time.perf_counter() - t
        t = time.perf_counter()
        model.query_sdf(enc, pts)
        t_batch = time.perf_counter() - t
    row["batch64_s"] = t_batch
    row["feat_share"] = t_feat / t_batch
    row["gflops"] = mlp_flops_per_point(cfg) * n / t_batch / 1e9
    per_query = t_batch / n

    def sdf_person(p: np.ndarray) -> np.ndarray:
        return person(p)

    for res in (256, 512):
        mcfg = MeshConfig(resolution=res)
        mesh = extract_mesh(sdf_person, mcfg)
        q = mesh.stats.queries
        row[f"q{res}"] = q
        row[f"frac{res}"] = mesh.stats.fraction
        row[f"verts{res}"] = len(mesh.vertices)
        if full or preset != "paper":
            # time the real network on the same query pattern: evaluate q random points in batches
            with torch.no_grad():
                t = time.perf_counter()
                done = 0
                while done < q:
                    k = min(mcfg.batch_points, q - done)
                    model.query_sdf(enc, pts[:, :k])
                    done += k
                row[f"oct{res}_s"] = time.perf_counter() - t
                row[f"oct{res}_est"] = False
        else:
            row[f"oct{res}_s"] = q * per_query
            row[f"oct{res}_est"] = True
        # colour query at the vertices (albedo + normals by autograd)
        v = torch.from_numpy(mesh.vertices).float()[None]
        t = time.perf_counter()
        for i in range(0, v.shape[1], 65536):
            model.query_with_normals(enc, v[:, i:i + 65536])
        row[f"colour{res}_s"] = time.perf_counter() - t
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", default="small,paper")
    ap.add_argument("--full", action="store_true", help="time paper's octree for real (slow on CPU)")
    args = ap.parse_args()
    peak = matmul_peak()
    print(f"threads: {torch.get_num_threads()}, fp32 matmul peak: {peak:.1f} GFLOP/s\n")
    rows = [bench(p, args.full) for p in args.presets.split(",")]
    hdr = ("| preset | params | input | encode s | 64³ batch s | feature-sampling share | SDF GFLOP/s (% peak) "
           "| 256³: queries (% dense) | 256³ octree s | 256³ colour s | 512³: queries (% dense) | 512³ octree s | 512³ colour s |")
    print(hdr)
    print("|" + "---|" * hdr.count("|")[:-1] if False else "|" + "|".join(["---"] * (hdr.count("|") - 1)) + "|")
    for r in rows:
        def o(res):
            return ("~" if r[f"oct{res}_est"] else "") + f"{r[f'oct{res}_s']:.1f}"
        print(f"| {r['preset']} | {r['params_M']:.1f} M | {r['input']}² | {r['encode_s']:.2f} | {r['batch64_s']:.2f} "
              f"| {100 * r['feat_share']:.0f} % | {r['gflops']:.1f} ({100 * r['gflops'] / peak:.0f} %) "
              f"| {r['q256']:,} ({100 * r['frac256']:.1f} %) | {o(256)} | {r['colour256_s']:.1f} "
              f"| {r['q512']:,} ({100 * r['frac512']:.1f} %) | {o(512)} | {r['colour512_s']:.1f} |")


if __name__ == "__main__":
    main()
