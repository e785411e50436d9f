"""Average the weights of several checkpoints of one run (stochastic weight averaging, offline).

    .venv/bin/python examples/average_checkpoints.py OUT.safetensors RUN/step-A.safetensors RUN/step-B.safetensors ...

A CPU run's batch of 8 makes single checkpoints noisy: on the real README photo the left lower
leg of small-body-d comes and goes from one 100-step checkpoint to the next. The mean of a few
consecutive checkpoints of the same run (same architecture, one basin) is a flatter, steadier
model (Izmailov et al., "Averaging Weights Leads to Wider Optima", 2018). Non-float tensors
(counters) are taken from the last checkpoint. OUT must not exist.
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch
from safetensors.torch import load_file

from phorhum_cli.io.checkpoints import atomic_save_tensors, read_metadata


def main() -> None:
    out, srcs = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
    if out.exists() or len(srcs) < 2:
        sys.exit(f"usage: {sys.argv[0]} NEW_OUT.safetensors CKPT CKPT [...] (OUT exists or too few inputs)")
    tensors = [load_file(str(p)) for p in srcs]
    keys = set(tensors[0])
    if any(set(t) != keys for t in tensors):
        sys.exit("checkpoints hold different tensors: not the same architecture")
    avg = {}
    for k in keys:
        last = tensors[-1][k]
        avg[k] = (torch.stack([t[k].double() for t in tensors]).mean(0).to(last.dtype)
                  if last.is_floating_point() else last)
    meta = read_metadata(srcs[-1])
    meta["averaged_from"] = ", ".join(p.name for p in srcs)
    atomic_save_tensors(avg, out, {k: str(v) for k, v in meta.items()})
    print(out)


if __name__ == "__main__":
    main()
