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
    min_score: float = typer.Option(0.5, "--min-score", help="With --all: skip people the detector is less "
                                    "sure of (0-1)."),
    min_height: float = typer.Option(64.0, "--min-height", help="With --all: skip people shorter than this, "
                                     "pixels of the photo."),
    min_visible: float = typer.Option(0.5, "--min-visible", help="With --all: skip people with less than this "
                                      "share of their body inside the photo (cut by the border)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace crops already in the output directory."),
) -> None:
    """Detect people and write square crops framed like phorhum's training images (+ JSON box/transform).

    With --all every person is cropped, numbered left to right, and the command says how many it
    found and why it skipped any (too small, cut by the image border, low confidence).
    """
    import logging

    from phorhum_cli.detect import GroupConfig, crop_group, crop_people, save_crop
    from phorhum_cli.io.images import check_writable_dir, load_image

    from .common import console

    logging.getLogger("absl").setLevel(logging.ERROR)
    img = load_image(image)
    if all_people:
        cfg = GroupConfig(min_score=min_score, min_height=min_height, min_visible=min_visible)
        results, skipped = crop_group(img, name=str(image), config=cfg, size=size, margin=margin, matte=matte)
        console.print(f"found {len(results)} {'person' if len(results) == 1 else 'people'}"
                      f"{f', skipped {len(skipped)}' if skipped else ''}")
        for s in skipped:
            x0, y0, x1, y1 = s.box
            console.print(f"skipped: box ({x0:.0f}, {y0:.0f}, {x1:.0f}, {y1:.0f}), {s.reason}")
    else:
        results = crop_people(img, name=str(image), all_people=False, size=size, margin=margin, matte=matte)
    out = check_writable_dir(out)
    stems = [f"{image.stem}_crop" if not all_people else f"{image.stem}_person{i}" for i in range(len(results))]
    if not overwrite:
        from phorhum_cli.detect.crop import crop_files
        from phorhum_cli.io.images import refuse_existing

        refuse_existing(p for s in stems for p in crop_files(out, s))
    for i, (r, stem) in enumerate(zip(results, stems)):
        paths = save_crop(r, out, stem)
        x0, y0, x1, y1 = r.box
        console.print(f"person {i}: box ({x0:.0f}, {y0:.0f}, {x1:.0f}, {y1:.0f})"
                      f"{' (partial, height estimated)' if r.partial else ''} -> {paths['crop']}")


def register(app: typer.Typer) -> None:
    app.command("detect")(detect)
