"""``phorhum rig RESULT_DIR...``: a skinned glTF avatar (avatar.glb) of each reconstruction."""
from __future__ import annotations

from pathlib import Path
from typing import List

import typer


def register(app: typer.Typer) -> None:
    app.command("rig")(rig)


def rig(
    results: List[Path] = typer.Argument(..., help="Result folders of `phorhum reconstruct` (with body.json)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing avatar.glb."),
) -> None:
    """Rig each reconstruction with its fitted Anny body: writes RESULT_DIR/avatar.glb.

    The surface takes skinning weights from the body (nearest body point in position and
    normal, inpainted where none fits, smoothed; four per vertex) after the body's pose is
    refitted to the surface. avatar.glb is a glTF 2.0 skinned mesh in the photo pose (Anny's
    104 bones, inverse bind matrices, JOINTS_0/WEIGHTS_0, the albedo texture of --texture
    results); `phorhum animate` re-poses it.
    """
    from rich.table import Table

    from ..avatar.animation import AVATAR_FILE, rig_result_dir
    from ..body.model import get_body
    from ..errors import OutputError
    from ..texture.bake import read_result_dir
    from .common import console, print_paths

    for r in results:  # refuse before any work
        read_result_dir(r)
        if (r / AVATAR_FILE).exists() and not overwrite:
            raise OutputError(f"{r / AVATAR_FILE} already exists; pass --overwrite to replace it")
    body = get_body("cpu")
    from ..io.memory import resume_gc

    resume_gc()  # the start-up is over (app.run paused the collector for it)
    table = Table(title="phorhum rig")
    for col in ("result", "vertices", "matched", "seconds", "output"):
        table.add_column(col)
    written = []
    for r in results:
        path, av = rig_result_dir(r, overwrite=overwrite, body=body)
        s = av.stats
        table.add_row(str(r), f"{s['vertices']:,}", f"{100 * s['matched_fraction']:.0f} %",
                      f"{s['rig_seconds'] + s.get('refine_seconds', 0):.1f}", str(path))
        written.append(path)
    console.print(table)
    print_paths("avatar", written)
