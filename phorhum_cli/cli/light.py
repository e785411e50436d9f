"""``phorhum light``: estimate the illumination code of a photo (from its person's crop, or the whole scene)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import LIGHT_FROM_HELP


def light(
    image: Path = typer.Argument(..., help="Any photo (JPEG/PNG): a scene or a person."),
    out: Path = typer.Option(Path("light.json"), "-o", "--out", help="Light file to write (JSON)."),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network (default: the shipped weights)."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    light_from: str = typer.Option("auto", "--light-from", help=LIGHT_FROM_HELP),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing light file."),
) -> None:
    """Write the 16-d illumination code l the encoder reads from IMAGE, and its SH9 fit.

    sh9 (9x3): shading s(n, l) = sum_k c_k Y_k(n), real orthonormal SH, Y-up like the meshes (see the file).
    """
    from phorhum_cli.io.checkpoints import load_model, resolve_device
    from phorhum_cli.io.images import load_image
    from phorhum_cli.io.memory import resume_gc
    from phorhum_cli.light import save_fitted_light
    from phorhum_cli.pipeline import check_light_from, photo_light

    from .common import console

    check_light_from(light_from)
    if not overwrite:
        from phorhum_cli.io.images import refuse_existing

        refuse_existing([out])
    img = load_image(image)
    dev = resolve_device(device)
    model = load_model(checkpoint, dev)
    resume_gc()  # the start-up is over (app.run paused the collector for it)
    code, kind = photo_light(model, img, str(image), dev, light_from)
    _, err = save_fitted_light(out, model, code, dev, source=f"{image} ({kind})",
                               checkpoint=None if checkpoint is None else str(checkpoint))
    console.print(f"light code read from the {'person' if kind == 'person' else 'whole scene'} ({code.size} values, |l| = {float((code ** 2).sum() ** 0.5):.3f}) "
                  f"and SH9 fit (relative error {err:.3f}) -> {out}")


def register(app: typer.Typer) -> None:
    app.command("light")(light)
