"""``phorhum composite``: put reconstructed people into a scene photo under its light."""
from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from .common import EXPOSURE_HELP, LIGHT_FROM_HELP


def composite(
    scene: Path = typer.Argument(..., help="Scene photo (JPEG/PNG) to composite into."),
    subjects: List[Path] = typer.Argument(..., help="Result directories of `phorhum reconstruct`, or photos (reconstructed on the fly)."),
    out: Path = typer.Option(Path("group.png"), "-o", "--out", help="Group picture to write (.png); companions share its name."),
    layout: Optional[Path] = typer.Option(None, "--layout", help='JSON: {"subjects": {NAME: {"x", "z", "yaw", "scale"}}, "ground", "focal"}.'),
    light: Optional[Path] = typer.Option(None, "--light", help="Use this light file instead of the scene's illumination."),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network (default: the subjects' or the shipped one)."),
    resolution: int = typer.Option(256, "--resolution", help="Mesh resolution for photos reconstructed on the fly."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    albedo: Optional[str] = typer.Option(None, "--albedo", help="photo (de-lit photo on the seen side) or network (the albedo field alone); default: each result's own (photo for photos reconstructed here)."),
    exposure: str = typer.Option("auto", "--exposure", help=EXPOSURE_HELP),
    light_from: str = typer.Option("auto", "--light-from", help=LIGHT_FROM_HELP),
) -> None:
    """Re-shade each subject with the scene's light code, stand them on one ground plane and composite."""
    from phorhum_cli.composite import make_group_picture

    from .common import console, exposure_line, parse_exposure, progress_callback

    with progress_callback() as cb:
        paths = make_group_picture(scene, subjects, out, layout=layout, checkpoint=checkpoint, light=light,
                                   device=device, resolution=resolution, overwrite=overwrite, progress=cb,
                                   albedo=albedo, exposure=parse_exposure(exposure),
                                   light_from=light_from)
    for k in ("image", "scene", "record"):
        console.print(f"{k}: {paths[k]}")
    console.print(f"layers: {', '.join(str(p.name) for k, p in paths.items() if k.startswith('layer'))}")
    console.print(exposure_line(json.loads(paths["record"].read_text())))


def register(app: typer.Typer) -> None:
    app.command("composite")(composite)
