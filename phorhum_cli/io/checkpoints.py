"""Checkpoints: weights in safetensors with the model config in its metadata. Never unpickles.

A checkpoint file ``X.safetensors`` holds every tensor of :class:`Phorhum`'s state dict and the
metadata keys ``format`` (= ``phorhum/1``) and ``model_config`` (JSON of ModelConfig). Extra
string metadata (training step, dataset, ...) may ride along.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import torch

from ..config import ModelConfig
from ..errors import CheckpointError, ConfigError
from .atomic import mkstemp

FORMAT = "phorhum/1"
WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
BODY_FREE_WEIGHTS = WEIGHTS_DIR / "phorhum-small.safetensors"
"""The shipped body-free network (ellipsoid prior): the fallback when a body fit fails."""
BODY_WEIGHTS = WEIGHTS_DIR / "phorhum-small-body.safetensors"
"""The shipped body-conditioned network, when there is one."""
DEFAULT_WEIGHTS = BODY_WEIGHTS if BODY_WEIGHTS.exists() else BODY_FREE_WEIGHTS
"""What every command loads without --checkpoint (README "Status" says which and why)."""


def atomic_save_tensors(tensors: dict[str, torch.Tensor], path: Path, metadata: dict[str, str]) -> None:
    """Write a safetensors file through a temporary name and an atomic rename."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, tmp, metadata=metadata)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_model(model: torch.nn.Module, path: Path, extra: dict[str, str] | None = None,
               half: bool = False) -> None:
    """Save ``model`` (a Phorhum) and its config to ``path`` (.safetensors), atomically.

    ``half`` stores floating tensors as fp16 (the shipped weights); loading casts back to fp32.
    """
    state = model.state_dict()
    if half:
        state = {k: (v.half() if v.is_floating_point() else v) for k, v in state.items()}
    meta = {"format": FORMAT, "model_config": model.cfg.to_json()}
    meta.update({k: str(v) for k, v in (extra or {}).items()})
    atomic_save_tensors(state, Path(path), meta)


def read_metadata(path: Path) -> dict[str, str]:
    """Return the safetensors metadata of ``path``, or raise CheckpointError naming the problem."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist; pass --checkpoint with a trained .safetensors file")
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a directory; pass the .safetensors file inside it")
    size = path.stat().st_size
    if size < 8:
        raise CheckpointError(f"checkpoint {path} is truncated ({size} bytes); re-download or re-train it")
    with open(path, "rb") as fh:
        head = fh.read(8)
        n = int.from_bytes(head, "little")
        if n <= 0 or n > 100_000_000 or n + 8 > size:
            raise CheckpointError(f"checkpoint {path} is not a safetensors file (or is truncated); "
                                  "phorhum checkpoints are .safetensors files written by `phorhum train`")
        try:
            header = json.loads(fh.read(n))
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise CheckpointError(f"checkpoint {path} has a corrupt header; re-download or re-train it") from None
    if not isinstance(header, dict):
        raise CheckpointError(f"checkpoint {path} has a corrupt header; re-download or re-train it")
    end = max((int(v["data_offsets"][1]) for k, v in header.items()
               if k != "__metadata__" and isinstance(v, dict) and "data_offsets" in v), default=0)
    if 8 + n + end > size:
        raise CheckpointError(f"checkpoint {path} is truncated ({size} of {8 + n + end} bytes); re-download or re-train it")
    meta = header.get("__metadata__") or {}
    if meta.get("format") != FORMAT or "model_config" not in meta:
        raise CheckpointError(f"{path} is a safetensors file but not a phorhum checkpoint (no phorhum metadata)")
    return meta


def load_config(path: Path) -> ModelConfig:
    """The ModelConfig stored in checkpoint ``path``."""
    try:
        return ModelConfig.from_json(read_metadata(path)["model_config"])
    except ConfigError as exc:
        raise CheckpointError(f"checkpoint {path} carries an invalid model config: {exc}") from None


def load_model(path: Path | str | None = None, device: str | torch.device = "cpu"):
    """Load a Phorhum network from a checkpoint (default: the weights shipped in the package).

    Raises CheckpointError for a missing, truncated, foreign or wrong-architecture file.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from ..model.phorhum import build_model

    if path is None:
        path = DEFAULT_WEIGHTS
        if not path.exists():
            raise CheckpointError(
                "no trained weights are shipped in this install yet; train one with "
                "`phorhum synth` + `phorhum train` (see README) and pass --checkpoint RUN/last.safetensors")
    path = Path(path)
    cfg = load_config(path)
    try:
        state = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {path} cannot be read ({exc}); re-download or re-train it") from None
    model = build_model(cfg)
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    missing, unexpected = [], []
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    wrong = [k for k in own if k in state and own[k].shape != state[k].shape]
    if missing or unexpected or wrong:
        what = (f"{len(missing)} missing, {len(unexpected)} unexpected, {len(wrong)} mis-shaped tensors"
                f" (e.g. {(missing + unexpected + wrong)[0]})")
        raise CheckpointError(f"checkpoint {path} does not match its architecture: {what}")
    model.load_state_dict(state)
    model.eval()
    return model.to(device)


def resolve_device(name: str = "auto") -> torch.device:
    """Parse ``auto|cpu|cuda[:N]`` into a torch.device, with a clear error if unavailable."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name.startswith("cuda"):
        if not torch.cuda.is_available():
            raise ConfigError(f"--device {name}: CUDA is not available on this machine; use --device cpu")
        try:
            dev = torch.device(name)
        except RuntimeError:
            raise ConfigError(f"--device {name!r} is not a device; use auto, cpu, cuda or cuda:N") from None
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) present")
        return dev
    raise ConfigError(f"--device {name!r} is not a device; use auto, cpu, cuda or cuda:N")
