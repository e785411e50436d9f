"""Training cost per step on this machine: prints a Markdown table (see README).

For each preset (model + train config of the same name, at its batch size, patch size and
sample counts): seconds per optimiser step, split into the forward pass without tracing, the
no-grad sign test + front/back sphere tracing, and the backward pass (+ Adam step). Data are the
analytic spheres of ``phorhum_cli.train.toy`` at the preset's image size. CUDA too if present.

    python benchmarks/train.py [--presets tiny,small,paper] [--steps 3] [--paper-batch 1] [--device cpu,cuda]

``paper`` runs with ``--paper-batch`` examples (default 1) unless its own batch fits.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from phorhum_cli import camera  # noqa: E402
from phorhum_cli.config import ModelConfig  # noqa: E402
from phorhum_cli.model.phorhum import build_model, count_parameters  # noqa: E402
from phorhum_cli.render.sphere_trace import RaySdf, trace_front_back  # noqa: E402
from phorhum_cli.train.config import TrainConfig  # noqa: E402
from phorhum_cli.train.data import StepBatchSampler, SynthTrainDataset, collate  # noqa: E402
from phorhum_cli.train.objective import PhorhumObjective  # noqa: E402
from phorhum_cli.train.toy import write_sphere_dataset  # noqa: E402


def _sync(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def bench(preset: str, dev: torch.device, steps: int, batch: int | None, root: Path) -> dict:
    mcfg = ModelConfig.preset(preset)
    tcfg = TrainConfig.preset(preset)
    if batch is not None:
        tcfg = tcfg.replace(batch_size=batch)
    res = max(mcfg.image_size, 64)
    data = root / f"{preset}-{res}"
    if not data.exists():
        write_sphere_dataset(data, max(tcfg.batch_size, 2), resolution=res, n_samples=2048)
    ds = SynthTrainDataset(data, tcfg, mcfg.image_size)
    sampler = StepBatchSampler(len(ds), tcfg.batch_size, 0, steps + 1, 0)
    torch.manual_seed(0)
    model = build_model(mcfg).to(dev)
    amp = torch.bfloat16 if dev.type == "cuda" and tcfg.amp == "bf16" else None
    obj = PhorhumObjective(model, tcfg, None, amp)
    opt = torch.optim.Adam(model.parameters(), lr=tcfg.lr)
    times = {"forward": [], "trace": [], "backward": []}
    for i, keys in enumerate(sampler):
        b = {k: v.to(dev) for k, v in collate([ds[k] for k in keys]).items()}
        _sync(dev)
        t0 = time.perf_counter()
        loss, _ = obj(b, 1.0)
        _sync(dev)
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        _sync(dev)
        t2 = time.perf_counter()
        # the tracing inside forward, timed alone on the same rays (no grad, as in training)
        with torch.no_grad():
            enc = model.encode(b["image"])
            dirs = camera.ray_directions_ndc(b["patch_uv"])
            _sync(dev)
            t3 = time.perf_counter()
            trace_front_back(RaySdf(model, enc, dirs), dirs.reshape(-1, 3), tcfg.sign_samples, tcfg.trace_steps,
                             tcfg.trace_eps, only=b["patch_mask"].reshape(-1) > 0.5)
            _sync(dev)
            t4 = time.perf_counter()
        if i == 0:
            continue  # warm-up
        times["trace"].append(t4 - t3)
        times["forward"].append(t1 - t0 - (t4 - t3))
        times["backward"].append(t2 - t1)
    mean = {k: sum(v) / len(v) for k, v in times.items()}
    peak = torch.cuda.max_memory_allocated(dev) / 2 ** 30 if dev.type == "cuda" else float("nan")
    return {"preset": preset, "device": str(dev), "params": count_parameters(model), "batch": tcfg.batch_size,
            "image": mcfg.image_size, "patch": f"{tcfg.n_patches}x{tcfg.patch_size}^2",
            "samples": tcfg.n_surface + tcfg.n_near + tcfg.n_uniform, **mean,
            "total": sum(mean.values()), "mem": peak}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="tiny,small,paper")
    ap.add_argument("--steps", type=int, default=3, help="timed steps per preset (after one warm-up)")
    ap.add_argument("--paper-batch", type=int, default=1)
    ap.add_argument("--device", default="cpu,cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--threads", type=int, default=0, help="torch threads on CPU (0 = default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for devname in args.device.split(","):
            dev = torch.device(devname)
            for p in args.presets.split(","):
                steps = args.steps if p != "paper" or dev.type == "cuda" else min(args.steps, 1)
                batch = args.paper_batch if p == "paper" and dev.type == "cpu" else None
                try:
                    rows.append(bench(p, dev, steps, batch, Path(tmp)))
                except (torch.OutOfMemoryError, MemoryError) as exc:  # out of memory: report, go on
                    print(f"{p} on {dev}: {exc.__class__.__name__}: {str(exc)[:120]}", file=sys.stderr)
                    continue
                print(_fmt(rows[-1]), file=sys.stderr, flush=True)
    print(f"\nTraining cost per step, torch {torch.__version__}, {torch.get_num_threads()} CPU threads\n")
    print("| preset | device | params | batch | image | patches | 3D samples | forward s | trace s | backward+Adam s | s/step | GPU GiB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(_fmt(r))


def _fmt(r: dict) -> str:
    return (f"| {r['preset']} | {r['device']} | {r['params'] / 1e6:.2f}M | {r['batch']} | {r['image']} | {r['patch']} | "
            f"{r['samples']} | {r['forward']:.3f} | {r['trace']:.3f} | {r['backward']:.3f} | {r['total']:.3f} | "
            f"{r['mem']:.1f} |")


if __name__ == "__main__":
    main()
