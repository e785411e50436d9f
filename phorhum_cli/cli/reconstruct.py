"""`phorhum reconstruct IMAGE...`: photo(s) of a person -> meshes, light code and previews."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("reconstruct")(reconstruct)


def reconstruct(
    images: List[Path] = typer.Argument(..., help="JPEG/PNG photos of one dressed person each."),
    out: Path = typer.Option(Path("out"), "-o", "--out", help="Output folder; each image gets OUT/<image name>/."),
    resolution: int = typer.Option(256, "--resolution", "-r", help="Marching-cubes grid resolution (power of two: 128, 256, 512...)."),
    checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", "-c", help="Model .safetensors file (default: the weights shipped with phorhum)."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    fmt: str = typer.Option("glb", "--format", "-f", help="Mesh format: glb, obj or ply."),
    detect: bool = typer.Option(True, "--detect/--no-detect", help="Find and crop the person first (--no-detect for pre-cropped, person-centred input)."),
    texture: bool = typer.Option(False, "--texture/--no-texture", help="Also bake the albedo into a UV atlas (textured .glb and .obj)."),
    texture_size: int = typer.Option(2048, "--texture-size", help="Atlas size in texels (with --texture)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing OUT/<image name>/ folder."),
    all_people: bool = typer.Option(False, "--all", help="Every person of a group photo: OUT/<image name>_person<i>/ "
                                    "each, numbered left to right, and OUT/<image name>_group/group.json."),
    min_height: float = typer.Option(64.0, "--min-height", help="With --all: skip people shorter than this, pixels."),
    silhouette: bool = typer.Option(True, "--silhouette/--no-silhouette", help="Keep the surface inside the cone of the detector's matte and reach out to its outline (no surface where the photo shows background; on by default; --no-silhouette leaves the network's own outline)."),
    albedo: str = typer.Option("photo", "--albedo", help="photo: the seen side de-lit from the full-resolution photo (I / s(n, l)), the network's colour-matched albedo elsewhere; network: the albedo field alone."),
    precision: str = typer.Option("auto", "--precision", help="Arithmetic of the meshing's network queries: auto (bfloat16 where the CPU multiplies it natively, else fp32), fp32 or bf16. Normals and colours are always fp32."),
    fov: Optional[float] = typer.Option(None, "--fov", help="With --all: the group photo's vertical field of view in degrees "
                                        "(default phorhum's 43.6), for the people's placement in group.json."),
) -> None:
    """Reconstruct a complete 3D person (geometry, albedo, shading, light) from each photo.

    Writes, per image: mesh_albedo and mesh_shaded (vertex colours), surface.npz, light.json,
    preview PNGs (front/back normals, albedo, shaded) and result.json. With --all, the same for
    every person found, plus the group folder with each person's crop, mask, box and transform.
    """
    early = None
    if detect and not all_people and images:
        # the first photo's detection and landmarks start now, in a torch-free process on the
        # other core, while torch and the network load here (body.detection: ~1 s of a run)
        from ..body.detection import EarlyDetection

        early = EarlyDetection(images[0])
    try:
        _reconstruct(images, out, resolution, checkpoint, device, fmt, detect, texture, texture_size, overwrite,
                     all_people, min_height, silhouette, albedo, precision, fov, early)
    finally:
        if early is not None:
            early.close()


def _reconstruct(images, out, resolution, checkpoint, device, fmt, detect, texture, texture_size, overwrite,
                 all_people, min_height, silhouette, albedo, precision, fov, early) -> None:
    from rich.table import Table

    from ..io.checkpoints import load_model, resolve_device
    from ..pipeline import reconstruct as run
    from .common import console, print_paths, progress_callback

    from ..texture.photo_albedo import check_source

    check_source(albedo)
    dev = resolve_device(device)
    model = load_model(checkpoint, dev)  # fail before any work if the checkpoint is bad
    table = Table(title="phorhum reconstruct")
    for col in ("image", "vertices", "faces", "SDF queries (% dense)", "seconds", "output"):
        table.add_column(col)
    if all_people:
        from ..detect import GroupConfig
        from ..pipeline import reconstruct_group

        if not detect:
            raise typer.BadParameter("--all finds the people itself; leave out --no-detect")
        cfg = GroupConfig(min_height=min_height)
        for image in images:
            with progress_callback() as cb:
                grp = reconstruct_group(image, out, checkpoint=checkpoint, resolution=resolution, device=device,
                                        fmt=fmt, texture=texture, texture_size=texture_size, overwrite=overwrite,
                                        progress=cb, model=model, config=cfg, fov_y_deg=fov,
                                        albedo=albedo, precision=precision)
            console.print(f"{image}: {grp['count']} {'person' if grp['count'] == 1 else 'people'}"
                          f"{', skipped ' + str(len(grp['skipped'])) if grp['skipped'] else ''} -> {grp['out_dir']}")
            for s in grp["skipped"]:
                console.print(f"skipped: box ({', '.join(f'{v:.0f}' for v in s['box'])}), {s['reason']}")
            for p in grp["people"]:
                st = p["stats"]
                table.add_row(f"{image} person {p['index']}", f"{st['vertices']:,}", f"{st['faces']:,}",
                              f"{st['queries']:,} ({100 * st['query_fraction']:.1f} %)", f"{p['seconds']:.1f}",
                              str(Path(grp["out_dir"]).parent / p["result"]))
        console.print(table)
        return
    written = []
    for image in images:
        with progress_callback() as cb:
            rec = run(image, out, checkpoint=checkpoint, resolution=resolution, device=device, fmt=fmt,
                      detect=detect, texture=texture, texture_size=texture_size, overwrite=overwrite,
                      progress=cb, model=model, albedo=albedo, silhouette=silhouette, precision=precision,
                      early=early)
        st, tm = rec["stats"], rec["timings"]
        table.add_row(str(image), f"{st['vertices']:,}", f"{st['faces']:,}",
                      f"{st['queries']:,} ({100 * st['query_fraction']:.1f} %)",
                      f"{sum(tm.values()):.1f}", rec["out_dir"])
        written.append(rec["out_dir"])
    console.print(table)
    print_paths("result", written)
