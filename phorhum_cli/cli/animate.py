"""``phorhum animate RESULT_DIR --pose NAME|FILE -o OUT``: the avatar re-posed and animated."""
from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    app.command("animate")(animate)


def animate(
    result: Path = typer.Argument(..., help="Result folder of `phorhum reconstruct` (with body.json)."),
    pose: str = typer.Option(..., "--pose", help="a-pose, t-pose, arms-up, walk, or a JSON file of per-bone "
                             "rotation vectors (radians, Anny local-ref)."),
    out: Path = typer.Option(..., "-o", "--out", help="Output folder (created; its parent must exist)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output folder."),
) -> None:
    """Re-pose the rigged reconstruction into POSE and write OUT/: posed.glb (the mesh in the
    pose, standing upright facing +Z on y = 0), pose.json, animation.glb (the skinned avatar
    with a clip: photo pose -> POSE, a hold, two walk cycles), strip.png (front and side
    pictures along the clip) and animate.json (timings). `--pose a-pose` canonicalises the
    person into Anny's neutral A-pose.
    """
    from ..avatar.animation import animate_result
    from .common import console

    rec = animate_result(result, pose, out, overwrite=overwrite)
    s = rec["seconds"]
    console.print(f"{rec['pose']}: {rec['frames']} frames, {rec['duration_s']:.1f} s clip; rig {s['rig']:.1f} s, "
                  f"animate {s['animate']:.1f} s, render {s['render']:.1f} s -> {out}")
