"""`phorhum info [CHECKPOINT]`: what a checkpoint (default: the shipped one) contains."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("info")(info)


def info(checkpoint: Optional[Path] = typer.Argument(None, help="A .safetensors checkpoint (default: shipped weights).")) -> None:
    """Print a checkpoint's model config, parameter count and training metadata."""
    from rich.table import Table

    from ..io.checkpoints import DEFAULT_WEIGHTS, load_model, read_metadata
    from ..model.phorhum import count_parameters
    from .common import console

    path = checkpoint or DEFAULT_WEIGHTS
    model = load_model(checkpoint)
    meta = read_metadata(path)
    t = Table(title=str(path))
    t.add_column("key")
    t.add_column("value")
    t.add_row("parameters", f"{count_parameters(model):,}")
    for k, v in sorted(meta.items()):
        t.add_row(k, v if len(v) < 200 else v[:200] + "...")
    console.print(t)
