"""``phorhum view``: write an offline viewer.html (three.js, meshes and photo inlined) into a result."""
from __future__ import annotations

from pathlib import Path

import typer


def view(
    result_dir: Path = typer.Argument(..., help="A result directory of `phorhum reconstruct` (or `phorhum bake`)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing viewer.html."),
) -> None:
    """Write RESULT_DIR/viewer.html: orbit the mesh (albedo, shaded, normals) beside the input photo.

    One file with three.js and the meshes inlined: open it from disk in any browser, offline.
    """
    from phorhum_cli.view import write_viewer

    from .common import console

    path = write_viewer(result_dir, overwrite=overwrite)
    console.print(f"viewer ({path.stat().st_size / 1e6:.1f} MB) -> {path}")
    console.print(f"open it in a browser: {path.resolve().as_uri()}")


def register(app: typer.Typer) -> None:
    app.command("view")(view)
