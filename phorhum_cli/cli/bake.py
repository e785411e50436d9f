"""``phorhum bake``: bake the albedo into a UV texture atlas (GLB + OBJ/MTL/PNG)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..texture.bake import MAX_FACES


def bake(
    source: Path = typer.Argument(..., help="A result directory of `phorhum reconstruct`, or a vertex-coloured mesh (.glb/.obj/.ply)."),
    out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output directory (default: the result directory itself, or the mesh's folder)."),
    size: int = typer.Option(2048, "--size", help="Texture side in texels (power of two)."),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network to query albedo with (default: the one in result.json)."),
    max_faces: int = typer.Option(MAX_FACES, "--max-faces", help="Decimate meshes above this many faces before unwrapping (xatlas's time grows faster than the face count)."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    albedo: Optional[str] = typer.Option(None, "--albedo", help="photo (de-lit photo on the seen side) or network (the albedo field alone); default: what the reconstruction chose (result.json)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace textured meshes already there (an earlier bake, or reconstruct --texture)."),
) -> None:
    """Unwrap the mesh (xatlas), query the albedo field per texel and write textured meshes."""
    import shutil
    import time

    from phorhum_cli.errors import MeshError
    from phorhum_cli.io.checkpoints import resolve_device
    from phorhum_cli.io.images import check_writable_dir
    from phorhum_cli.texture import bake_mesh_file, bake_result_dir

    from .common import console, progress_callback

    from phorhum_cli.texture.photo_albedo import check_source

    if albedo is not None:
        check_source(albedo)
    t = time.perf_counter()
    if not source.exists():
        raise MeshError(f"{source}: no such file or directory; pass a result directory or a mesh file")
    in_place = source.is_dir() and (out is None or Path(out).resolve() == source.resolve())
    if not overwrite and (in_place or not source.is_dir()):  # (a copy to another -o checks its target below)
        from phorhum_cli.io.images import refuse_existing
        from phorhum_cli.texture.bake import textured_files

        stem = "mesh_textured" if in_place else f"{source.stem}_textured"
        refuse_existing(textured_files(source if in_place else (out or source.parent), stem),
                        "pass --overwrite to bake again, or choose another -o")
    from phorhum_cli.io.memory import resume_gc

    resume_gc()  # the imports are done (app.run paused the collector for them)
    with progress_callback() as cb:
        if source.is_dir():
            dev = resolve_device(device)
            if out is not None and Path(out).resolve() != source.resolve():
                from phorhum_cli.errors import OutputError
                from phorhum_cli.texture.bake import read_result_dir

                read_result_dir(source)  # refuse a folder that is not a result before copying it
                if source.resolve() in Path(out).resolve().parents:
                    raise OutputError(f"-o {out} lies inside {source}, which would be copied into itself; "
                                      "choose an --out outside it")
                out = check_writable_dir(out)
                target = out / source.name
                if target.exists():
                    raise OutputError(f"{target} already exists; choose another --out")
                shutil.copytree(source, target)
                try:
                    paths = bake_result_dir(target, size=size, device=dev, progress=cb,
                                            checkpoint=checkpoint, max_faces=max_faces, albedo=albedo)
                except BaseException:
                    shutil.rmtree(target, ignore_errors=True)  # no partial output
                    raise
            else:
                paths = bake_result_dir(source, size=size, device=dev, progress=cb,
                                        checkpoint=checkpoint, max_faces=max_faces, albedo=albedo)
        else:
            paths = bake_mesh_file(source, check_writable_dir(out or source.parent), size=size,
                                   max_faces=max_faces, progress=cb)
    for k, p in paths.items():
        console.print(f"{k}: {p}")
    console.print(f"baked in {time.perf_counter() - t:.1f} s")


def register(app: typer.Typer) -> None:
    app.command("bake")(bake)
