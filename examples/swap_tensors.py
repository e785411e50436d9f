"""Put back some of a checkpoint's tensors from another checkpoint of the same architecture (offline).

    .venv/bin/python examples/swap_tensors.py OUT.safetensors BASE.safetensors DONOR.safetensors PREFIX[,PREFIX...] [--config-from-donor]

OUT is BASE with every tensor whose name starts with one of the prefixes (``unet.``, ``illum.``,
``shading.``, ``field.``) taken from DONOR; the metadata (model config, lineage) is BASE's, or
with ``--config-from-donor`` its model config is DONOR's (e.g. to drop a setting BASE was
trained with). Used to ask which part of a fine-tuned network carries a change: the twenty-fifth
session's hybrids of small-body-s's soup and the shipped weights (`eval/hybrid-*`) showed that the
photo's exposure lives in the U-Net, not in the light head that reads it. OUT must not exist.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from safetensors.torch import load_file

from phorhum_cli.io.checkpoints import atomic_save_tensors, read_metadata


def main() -> None:
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) != 4 or Path(args[0]).exists():
        sys.exit(f"usage: {sys.argv[0]} NEW_OUT.safetensors BASE DONOR PREFIX[,PREFIX] [--config-from-donor] "
                 "(OUT exists or wrong arguments)")
    out, base, donor = Path(args[0]), Path(args[1]), Path(args[2])
    prefixes = tuple(p.strip() for p in args[3].split(",") if p.strip())
    b, d = load_file(str(base)), load_file(str(donor))
    if set(b) != set(d):
        sys.exit("checkpoints hold different tensors: not the same architecture")
    swapped = [k for k in b if k.startswith(prefixes)]
    if not swapped:
        sys.exit(f"no tensor starts with {', '.join(prefixes)}")
    tensors = {k: (d[k] if k in swapped else v) for k, v in b.items()}
    meta = {k: v if isinstance(v, str) else json.dumps(v) for k, v in read_metadata(base).items()}
    if "--config-from-donor" in sys.argv:
        dm = read_metadata(donor)["model_config"]
        meta["model_config"] = dm if isinstance(dm, str) else json.dumps(dm)
    meta["swapped_in"] = f"{', '.join(prefixes)} from {donor.name} ({sum(d[k].numel() for k in swapped)} values)"
    atomic_save_tensors(tensors, out, meta)
    print(out, meta["swapped_in"])


if __name__ == "__main__":
    main()
