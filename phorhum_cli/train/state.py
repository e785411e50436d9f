"""Resumable training state in safetensors: model + Adam moments + step + RNG states.

``RUN/state.safetensors`` holds ``model.<name>`` for every state-dict tensor,
``adam.<i>.exp_avg`` / ``adam.<i>.exp_avg_sq`` / ``adam.<i>.step`` for the i-th parameter of
``model.parameters()``, ``rng.torch`` (and ``rng.cuda.<d>``); JSON metadata carries the step,
both configs and the NumPy / Python RNG states. Model weights live in the same file as the
optimiser so a kill between two writes can never pair weights and moments of different steps.
Never pickled.
"""
from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import torch

from ..errors import CheckpointError
from ..io.checkpoints import atomic_save_tensors

STATE_FORMAT = "phorhum-train-state/1"


def save_state(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer, step: int,
               extra: dict[str, str]) -> None:
    """Write model + optimiser + RNG state at ``step`` to ``path`` atomically."""
    tensors: dict[str, torch.Tensor] = {f"model.{k}": v for k, v in model.state_dict().items()}
    params = list(model.parameters())
    for i, p in enumerate(params):
        st = opt.state.get(p)
        if not st:
            continue
        for key in ("exp_avg", "exp_avg_sq", "step"):
            v = st[key]
            tensors[f"adam.{i}.{key}"] = v if torch.is_tensor(v) else torch.tensor(float(v))
    tensors["rng.torch"] = torch.get_rng_state()
    if torch.cuda.is_available():
        for d, s in enumerate(torch.cuda.get_rng_state_all()):
            tensors[f"rng.cuda.{d}"] = s
    np_state = np.random.get_state()
    meta = {"format": STATE_FORMAT, "step": str(step),
            "lr": json.dumps([g["lr"] for g in opt.param_groups]),
            "rng_numpy": json.dumps([np_state[0], np_state[1].tolist(), *np_state[2:]]),
            "rng_python": json.dumps(_py_state_to_json(random.getstate()))}
    meta.update(extra)
    atomic_save_tensors(tensors, path, meta)


def _py_state_to_json(s):
    return [s[0], list(s[1]), s[2]]


def load_state(path: Path, model: torch.nn.Module, opt: torch.optim.Optimizer) -> tuple[int, dict[str, str]]:
    """Restore ``model``, ``opt`` and the global RNGs from ``path``; returns (step, metadata)."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"--resume: {path} does not exist; start without --resume")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"--resume: {path} cannot be read ({exc}); start a fresh run") from None
    if meta.get("format") != STATE_FORMAT:
        raise CheckpointError(f"--resume: {path} is not a phorhum training state")
    dev = next(model.parameters()).device
    own = model.state_dict()
    msd = {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}
    if set(msd) != set(own) or any(msd[k].shape != own[k].shape for k in own):
        raise CheckpointError(f"--resume: {path} was trained with another model config")
    model.load_state_dict(msd)
    params = list(model.parameters())
    for i, p in enumerate(params):
        if f"adam.{i}.exp_avg" not in tensors:
            continue
        opt.state[p] = {"exp_avg": tensors[f"adam.{i}.exp_avg"].to(dev),
                        "exp_avg_sq": tensors[f"adam.{i}.exp_avg_sq"].to(dev),
                        "step": tensors[f"adam.{i}.step"].float()}
    for g, lr in zip(opt.param_groups, json.loads(meta["lr"])):
        g["lr"] = lr
    torch.set_rng_state(tensors["rng.torch"])
    if torch.cuda.is_available():
        states = [tensors[k] for k in sorted(k for k in tensors if k.startswith("rng.cuda."))]
        if len(states) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(states)
    s = json.loads(meta["rng_numpy"])
    np.random.set_state((s[0], np.asarray(s[1], dtype=np.uint32), *s[2:]))
    p = json.loads(meta["rng_python"])
    random.setstate((p[0], tuple(p[1]), p[2]))
    return int(meta["step"]), meta
