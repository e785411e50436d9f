"""``phorhum fit IMAGE...``: the Anny body (shape, pose, placement) of the person in each photo."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("fit")(fit)
    app.command("fit-dataset")(fit_dataset)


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

    from ..errors import OutputError
    from ..io.images import check_writable_dir

    logging.getLogger("absl").setLevel(logging.ERROR)
    out_root = check_writable_dir(out)
    for image in images:  # refuse before any work: nothing is overwritten without --overwrite
        t = out_root / image.stem
        if not overwrite and ((t / "body.json").exists() or (t.exists() and not (t / "result.json").exists())):
            raise OutputError(f"{t} already holds a result; pass --overwrite to replace it or choose another --out")
    # the first photo's detection and landmarks start now, in a torch-free process, while torch
    # and the body load here (body.detection)
    from ..body.detection import EarlyDetection

    early = EarlyDetection(images[0]) if images else None
    try:
        _fit(images, out_root, device, overwrite, early)
    finally:
        if early is not None:
            early.close()


def _fit(images, out_root, device, overwrite, early) -> None:
    from rich.table import Table

    from ..body.model import get_body
    from ..body.photo import fit_photo, save_fit, unseen_parts
    from ..io.checkpoints import resolve_device
    from ..io.images import load_image
    from ..io.memory import resume_gc
    from .common import console, print_paths, progress_callback

    dev = resolve_device(device)
    body = get_body(dev)
    table = Table(title="phorhum fit")
    for col in ("image", "facing", "keypoint residual px", "converged", "seconds", "output"):
        table.add_column(col)
    written = []
    for image in images:
        img = load_image(image)
        with progress_callback() as cb:
            pf = fit_photo(img, name=str(image), device=dev, progress=cb,
                           detected=None if early is None else early.result(image))
        folder = save_fit(out_root, image.stem, body, pf, str(image), overwrite=overwrite)
        resume_gc()  # the start-up is over (app.run paused the collector for it)
        f = pf.fit
        if not f.converged:
            console.print(f"[yellow]warning:[/] {image}: the fit did not converge (mean keypoint residual "
                          f"{f.mean_residual_px:.1f} px); body.json says converged: false")
        for part in unseen_parts(pf.landmarks):
            console.print(f"[yellow]warning:[/] {image}: the photo does not show the person's {part}: their pose "
                          "is guessed, not seen")
        table.add_row(str(image), f.facing, f"{f.mean_residual_px:.1f}", "yes" if f.converged else "no",
                      f"{sum(pf.seconds.values()):.1f}", str(folder))
        written.append(folder)
    console.print(table)
    print_paths("result", written)


def fit_dataset(
    data: Path = typer.Argument(..., help="A dataset folder written by `phorhum synth` (e.g. data/train)."),
    stride: int = typer.Option(1, "--stride", min=1, help="Fit every K-th example."),
    offset: int = typer.Option(0, "--offset", min=0, help="Start at this example (with --stride: a share of the set per job)."),
    limit: Optional[int] = typer.Option(None, "--limit", "-n", min=1, help="Fit at most N examples."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Refit examples that already have a fit."),
    mattes: bool = typer.Option(False, "--mattes", help="Also store MediaPipe's matte of each picture (ex-*.matte.png), for training on detector mattes (`--set detector_matte_share=0.5`)."),
    threads: int = typer.Option(0, "--threads", min=0, help="CPU threads of torch in this process (0 = torch's default). Give 1 when several jobs share the cores (--stride/--offset): on 2 cores two jobs with torch's default ran 6-9x slower than with 1 each."),
) -> None:
    """Fit the body to a generated dataset's own pictures, as `reconstruct` fits a photo.

    Writes shard-*/ex-*.fit.json beside each example (skipping those already fitted, so an
    interrupted run resumes). Training around fitted bodies (`--set fitted_body_share=0.5`)
    uses these instead of the perturbed true body for that share of its draws; with `--mattes`,
    training on detector mattes (`--set detector_matte_share=0.5`) mattes that share of its
    inputs with MediaPipe's segmentation instead of the render's exact mask.
    """
    import logging

    from ..body.dataset_fits import fit_dataset as run_fits
    from ..body.model import get_body
    from ..io.checkpoints import resolve_device
    from .common import console, progress_callback

    logging.getLogger("absl").setLevel(logging.ERROR)
    if threads:
        import torch

        torch.set_num_threads(threads)
    body = get_body(resolve_device(device))
    with progress_callback() as cb:
        counts = run_fits(body, data, stride=stride, offset=offset, limit=limit, overwrite=overwrite, progress=cb,
                          mattes=mattes)
    extra = f", {counts['mattes']} mattes written ({counts['no_matte']} pictures without a person)" if mattes else ""
    console.print(f"{data}: {counts['fitted']} fitted ({counts['converged']} converged), {counts['failed']} without "
                  f"landmarks, {counts['skipped']} already fitted, of {counts['examples']}{extra} ({counts['seconds']:.0f} s)")
