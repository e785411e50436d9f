"""A checkpoint with fields of its model config changed, the weights as they are (README, "The network").

    .venv/bin/python examples/set_model_config.py OUT.safetensors IN.safetensors KEY=VALUE [KEY=VALUE ...]

For what only the bounds or switches of the body prior change (``body_residual_arms``,
``body_residual_arms_back``, ``body_carve``): evaluate or reconstruct with OUT as ``-c`` to see
what the setting does to trained weights. VALUE is read as JSON (``0.1``, ``true``); the config
is validated as ``ModelConfig`` validates every config. OUT must not exist.
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from safetensors.torch import load_file

from phorhum_cli.config import ModelConfig
from phorhum_cli.io.checkpoints import atomic_save_tensors, read_metadata


def main() -> None:
    if len(sys.argv) < 4 or Path(sys.argv[1]).exists() or not all("=" in a for a in sys.argv[3:]):
        sys.exit(__doc__)
    out, src = Path(sys.argv[1]), Path(sys.argv[2])
    meta = {k: v if isinstance(v, str) else json.dumps(v) for k, v in read_metadata(src).items()}
    cfg = ModelConfig.from_json(meta["model_config"])
    names = {f.name for f in dataclasses.fields(cfg)}
    changes = {}
    for a in sys.argv[3:]:
        k, v = a.split("=", 1)
        if k not in names:
            sys.exit(f"ModelConfig has no field {k!r}")
        changes[k] = json.loads(v)
    cfg = dataclasses.replace(cfg, **changes)
    meta["model_config"] = cfg.to_json()
    meta["config_changed"] = json.dumps(changes)
    atomic_save_tensors(load_file(str(src)), out, meta)
    print(out, meta["config_changed"])


if __name__ == "__main__":
    main()
