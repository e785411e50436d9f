"""``phorhum relight``: re-shade a reconstruction under the light of another photo or light file."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from .common import EXPOSURE_HELP, LIGHT_FROM_HELP


def relight(
    result_dir: Path = typer.Argument(..., help="A result directory of `phorhum reconstruct`."),
    from_image: Optional[Path] = typer.Option(None, "--from", help="Photo whose illumination to use."),
    light_file: Optional[Path] = typer.Option(None, "--light", help="Light file (from `phorhum light`)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output directory (default: RESULT_DIR/relit)."),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network (default: the one in result.json)."),
    frames: int = typer.Option(8, "--frames", help="Views in the turntable strip."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output directory."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    albedo: Optional[str] = typer.Option(None, "--albedo", help="photo (de-lit photo on the seen side) or network (the albedo field alone); default: what the reconstruction chose (result.json)."),
    exposure: str = typer.Option("auto", "--exposure", help=EXPOSURE_HELP),
    light_from: str = typer.Option("auto", "--light-from", help=LIGHT_FROM_HELP),
) -> None:
    """New shaded colours a * s(n, l_new): relit mesh, front/back renders, turntable strip."""
    from phorhum_cli.errors import ConfigError
    from phorhum_cli.io.checkpoints import resolve_device
    from phorhum_cli.io.images import load_image
    from phorhum_cli.light import load_light, relight_result_dir
    from phorhum_cli.pipeline import check_light_from, photo_light
    from phorhum_cli.texture.bake import resolve_model, read_result_dir

    from .common import console, exposure_line, parse_exposure, progress_callback

    if (from_image is None) == (light_file is None):
        raise ConfigError("pass exactly one of --from IMAGE or --light light.json")
    if from_image is not None and from_image.suffix.lower() == ".json":
        raise ConfigError(f"--from takes a photo; {from_image} is a light file: pass it with --light {from_image}")
    if albedo is not None:
        from phorhum_cli.texture.photo_albedo import check_source

        check_source(albedo)
    exp = parse_exposure(exposure)
    check_light_from(light_from)
    if not 1 <= frames <= 64:
        raise ConfigError(f"--frames {frames} must be between 1 and 64")
    record, _ = read_result_dir(result_dir)
    dev = resolve_device(device)
    from phorhum_cli.io.checkpoints import load_model
    model = resolve_model(record, checkpoint, dev, None) or load_model(None, dev)
    from phorhum_cli.io.memory import resume_gc

    resume_gc()  # the start-up is over (app.run paused the collector for it)
    if from_image is not None:
        code, kind = photo_light(model, load_image(from_image), str(from_image), dev, light_from)
        source = str(from_image)
    else:
        code, source, kind = load_light(light_file, model.cfg.illum_dim), str(light_file), None
    with progress_callback() as cb:
        paths = relight_result_dir(result_dir, code, out or (result_dir / "relit"), model, dev,
                                   frames=frames, light_source=source, overwrite=overwrite, progress=cb,
                                   albedo=albedo, exposure=exp, light_from=kind)
    for k in ("mesh_relit", "front", "back", "turntable", "textured_glb"):
        if k in paths:
            console.print(f"{k}: {paths[k]}")
    console.print(exposure_line(json.loads(paths["record"].read_text())))


def register(app: typer.Typer) -> None:
    app.command("relight")(relight)
