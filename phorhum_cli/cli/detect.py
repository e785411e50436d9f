"""``phorhum detect``: find the person (or everyone) in a photo and write training-framed crops."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def detect(
    image: Path = typer.Argument(..., exists=False, dir_okay=False, help="Photo (JPEG/PNG)."),
    out: Path = typer.Option(Path("crops"), "-o", "--out", help="Output directory."),
    all_people: bool = typer.Option(False, "--all", help="One crop per person instead of the most prominent one."),
    matte: bool = typer.Option(False, "--matte", help="Whiten the background using the person's mask."),
    margin: Optional[float] = typer.Option(None, "--margin", help="Share of the crop side above and below a "
                                           "full-height person (default: the training framing, "
                                           "(1 - SUBJECT_HEIGHT_FRACTION) / 2)."),
    size: int = typer.Option(512, "--size", help="Side of the square crops, pixels."),
) -> None:
    """Detect people and write square crops framed like phorhum's training images (+ JSON box/transform)."""
    import logging

    from phorhum_cli.detect import crop_people, save_crop
    from phorhum_cli.io.images import check_writable_dir, load_image

    from .common import console

    logging.getLogger("absl").setLevel(logging.ERROR)
    img = load_image(image)
    results = crop_people(img, name=str(image), all_people=all_people, size=size, margin=margin, matte=matte)
    out = check_writable_dir(out)
    for i, r in enumerate(results):
        stem = f"{image.stem}_crop" if not all_people else f"{image.stem}_person{i}"
        paths = save_crop(r, out, stem)
        x0, y0, x1, y1 = r.box
        console.print(f"person {i}: box ({x0:.0f}, {y0:.0f}, {x1:.0f}, {y1:.0f})"
                      f"{' (partial, height estimated)' if r.partial else ''} -> {paths['crop']}")


def register(app: typer.Typer) -> None:
    app.command("detect")(detect)
