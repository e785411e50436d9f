"""``phorhum fit IMAGE...``: the Anny body (shape, pose, placement) of the person in each photo."""
from __future__ import annotations

from pathlib import Path
from typing import List

import typer


def register(app: typer.Typer) -> None:
    app.command("fit")(fit)


def fit(
    images: List[Path] = typer.Argument(..., help="JPEG/PNG photos of one person each (full body works best)."),
    out: Path = typer.Option(Path("out"), "-o", "--out", help="Output folder; each image gets OUT/<image name>/."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing body files / result folders."),
) -> None:
    """Fit the Anny body to MediaPipe's landmarks and mask of each photo, in phorhum's camera.

    Writes, per image, OUT/<image name>/: body.json (phorhum-body/1: phenotype, per-bone
    rotations, placement, crop, energies, keypoint residuals, fit time, converged), body.glb
    (Y-up, standing on y = 0) and body_overlay.png. If OUT/<image name>/ already holds a
    `phorhum reconstruct` result, the body files are added to it and body.glb overlays its meshes.
    """
    import logging

    from rich.table import Table

    from ..body.model import get_body
    from ..body.photo import fit_photo, save_fit, unseen_parts
    from ..errors import OutputError
    from ..io.checkpoints import resolve_device
    from ..io.images import check_writable_dir, load_image
    from .common import console, progress_callback

    logging.getLogger("absl").setLevel(logging.ERROR)
    out_root = check_writable_dir(out)
    for image in images:  # refuse before any work: nothing is overwritten without --overwrite
        t = out_root / image.stem
        if not overwrite and ((t / "body.json").exists() or (t.exists() and not (t / "result.json").exists())):
            raise OutputError(f"{t} already holds a result; pass --overwrite to replace it or choose another --out")
    dev = resolve_device(device)
    body = get_body(dev)
    table = Table(title="phorhum fit")
    for col in ("image", "facing", "keypoint residual px", "converged", "seconds", "output"):
        table.add_column(col)
    for image in images:
        img = load_image(image)
        with progress_callback() as cb:
            pf = fit_photo(img, name=str(image), device=dev, progress=cb)
        folder = save_fit(out_root, image.stem, body, pf, str(image), overwrite=overwrite)
        f = pf.fit
        if not f.converged:
            console.print(f"[yellow]warning:[/] {image}: the fit did not converge (mean keypoint residual "
                          f"{f.mean_residual_px:.1f} px); body.json says converged: false")
        for part in unseen_parts(pf.landmarks):
            console.print(f"[yellow]warning:[/] {image}: the photo does not show the person's {part}: their pose "
                          "is guessed, not seen")
        table.add_row(str(image), f.facing, f"{f.mean_residual_px:.1f}", "yes" if f.converged else "no",
                      f"{sum(pf.seconds.values()):.1f}", str(folder))
    console.print(table)
