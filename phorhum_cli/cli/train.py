"""`phorhum train --data DIR --out RUN`: train a PHORHUM network on a synth dataset.

Several GPUs / nodes: ``torchrun --nproc_per_node N -m phorhum_cli train --data DIR --out RUN``.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("train")(train)


def _parse_sets(items: List[str], cls=None, flag: str = "--set") -> dict:
    """``flag`` key=value pairs -> changes of the dataclass ``cls`` (default TrainConfig), typed by
    the field's default."""
    import dataclasses

    from ..errors import ConfigError
    from ..train.config import TrainConfig

    cls = cls or TrainConfig
    fields = {f.name: f for f in dataclasses.fields(cls)
              if isinstance(f.default, (bool, int, float, str))}
    out = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in fields:
            raise ConfigError(f"{flag} {item!r}: expected FIELD=VALUE with FIELD one of {', '.join(sorted(fields))}")
        default = fields[key].default
        try:
            if isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(raw)
                val = raw.lower() in ("true", "1")
            else:
                val = type(default)(raw)
        except ValueError:
            raise ConfigError(f"{flag} {item!r}: {raw!r} is not a valid {type(default).__name__}") from None
        out[key] = val
    return out


def train(
    data: Path = typer.Option(..., "--data", exists=True, file_okay=False, help="Dataset folder written by `phorhum synth` (holds dataset.json)."),
    out: Path = typer.Option(..., "--out", help="Run folder: checkpoints, log.csv, val/ renders."),
    config: str = typer.Option("small", "--config", help="Model + training preset: tiny, small or paper."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Total optimiser steps (default: the preset's)."),
    batch_size: Optional[int] = typer.Option(None, "--batch-size", help="Examples per step and per process."),
    resume: bool = typer.Option(False, "--resume", help="Continue RUN from its last checkpoint, bit for bit."),
    checkpoint_every: Optional[int] = typer.Option(None, "--checkpoint-every", help="Write RUN/last + RUN/state every K steps."),
    keep_every: Optional[int] = typer.Option(None, "--keep-every", help="Also keep RUN/step-XXXXXXX.safetensors every N checkpoints (0 = never)."),
    val_every: Optional[int] = typer.Option(None, "--val-every", help="Validation render every M steps (0 = never)."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N (torchrun: one GPU per process)."),
    vgg_weights: Optional[Path] = typer.Option(None, "--vgg-weights", exists=True, dir_okay=False, help="VGG16 .safetensors for the perceptual loss (default: 1 - SSIM)."),
    workers: int = typer.Option(2, "--workers", min=0, help="Data loading processes."),
    init: Optional[Path] = typer.Option(None, "--init", exists=True, dir_okay=False, help="Start from these weights (.safetensors) instead of a fresh network."),
    lr: Optional[float] = typer.Option(None, "--lr", help="Initial learning rate (default: the preset's)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="Override any TrainConfig field, e.g. --set g1_ramp_steps=3000 --set lr_decay_steps=5000 (repeatable)."),
    model_set: Optional[List[str]] = typer.Option(None, "--model-set", help="Override a scalar ModelConfig field of a new run, e.g. --model-set body_carve=0.03 (repeatable; a resumed run keeps its model)."),
    threads: int = typer.Option(0, "--threads", min=0, help="CPU threads of torch per process (0 = torch's default; on a busy machine 1 is often fastest)."),
) -> None:
    """Train on DIR, writing RUN/last.safetensors (use with --checkpoint), RUN/log.csv and RUN/val/."""
    import logging
    import os

    from rich.logging import RichHandler
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from ..config import ModelConfig
    from ..io.checkpoints import resolve_device
    from ..train.config import TrainConfig
    from ..train.trainer import check_run_folder, saved_configs
    from ..train.trainer import train as run
    from .common import console

    import torch

    if threads:
        torch.set_num_threads(threads)
    rank = int(os.environ.get("RANK", "0"))
    logging.basicConfig(level=logging.INFO if rank == 0 else logging.WARNING, format="%(message)s",
                        handlers=[RichHandler(console=console, show_path=False)], force=True)
    changes = {k: v for k, v in dict(steps=steps, batch_size=batch_size, checkpoint_every=checkpoint_every,
                                     keep_every=keep_every, val_every=val_every, lr=lr).items() if v is not None}
    changes.update(_parse_sets(set_ or []))
    check_run_folder(out, resume)
    saved = saved_configs(out) if resume else None
    if saved is not None:  # a resumed run keeps its configs; only options given here change
        model_cfg, train_cfg = saved[0], saved[1].replace(**changes)
    else:
        model_cfg, train_cfg = ModelConfig.preset(config), TrainConfig.preset(config).replace(**changes)
        model_changes = _parse_sets(model_set or [], ModelConfig, "--model-set")
        if model_changes:
            import dataclasses

            model_cfg = dataclasses.replace(model_cfg, **model_changes)
    dev = resolve_device(device)

    if rank != 0:
        run(data, out, model_cfg, train_cfg, dev, resume=resume, vgg_weights=vgg_weights, workers=workers, init=init)
        return
    progress = Progress(TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                        TimeElapsedColumn(), TimeRemainingColumn(), console=console)
    with progress:
        task = progress.add_task("train", total=train_cfg.steps, info="")

        def cb(done: int, total: int, row: dict[str, float]) -> None:
            info = f"loss {row['total']:.4f}  acc {row['acc_uniform']:.3f}  {row['sec_per_step']:.2f}s/step"
            progress.update(task, completed=done, total=total, info=info)

        last = run(data, out, model_cfg, train_cfg, dev, resume=resume, vgg_weights=vgg_weights,
                   workers=workers, init=init, progress=cb).last
    console.print(f"trained to step {int(last['step'])}: loss {last.get('total', float('nan')):.4f}; "
                  f"weights in {out / 'last.safetensors'}")
