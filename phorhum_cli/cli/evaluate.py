"""`phorhum evaluate`: score checkpoints on a generated test set or a user's scan (paper Table 2)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    app.command("evaluate")(evaluate)


def evaluate(
    data: Optional[Path] = typer.Option(None, "--data", "-d", help="Test set folder written by `phorhum synth`."),
    scan: Optional[Path] = typer.Option(None, "--scan", help="A textured or vertex-coloured scan (OBJ, PLY, GLB) to render and evaluate on, instead of --data."),
    scan_unit: str = typer.Option("m", "--scan-unit", help="Length unit of the scan file: m, cm or mm."),
    scan_up: str = typer.Option("y", "--scan-up", help="Up axis of the scan file: y, z, -y, -z, x, -x."),
    scan_yaws: str = typer.Option("0,90,180,270", "--scan-yaws", help="Comma-separated yaws (degrees) to render the scan at."),
    render_size: int = typer.Option(256, "--render-size", help="Pixel size of the scan renders."),
    checkpoint: Optional[List[Path]] = typer.Option(None, "--checkpoint", "-c", help="Model .safetensors file; repeat for an ablation table (default: the shipped weights)."),
    resolution: int = typer.Option(256, "--resolution", "-r", help="Marching-cubes resolution of the reconstructions (power of two)."),
    limit: Optional[int] = typer.Option(None, "--limit", "-n", help="Evaluate only the first N examples (after --stride)."),
    stride: int = typer.Option(1, "--stride", min=1, help="Take every K-th example (e.g. 5 on the 20 x 5 test split: one light per subject)."),
    points: int = typer.Option(100_000, "--points", help="Surface samples per mesh for Chamfer and NC."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output folder (default: eval/<dataset or scan name>)."),
    feature_interp: Optional[str] = typer.Option(None, "--feature-interp", help="Read the checkpoints' pixel-aligned features with bilinear or bicubic interpolation instead of the mode their config stores (same weights)."),
    body: str = typer.Option("fit", "--body", help="Body-prior networks: 'fit' the body to each picture (as reconstruct does) or use the example's 'true' body."),
    residual: bool = typer.Option(True, "--residual/--no-residual", help="--no-residual: switch f's SDF output off (a body-prior network then gives the fitted body alone)."),
    silhouette: bool = typer.Option(False, "--silhouette/--no-silhouette", help="Keep the surface inside the cone of the example's mask and reach out to its outline, as reconstruct does with the detector's matte by default (off here, to compare with earlier evaluations)."),
    matte: str = typer.Option("true", "--matte", help="The matte the network's input is cut out with: the example's 'true' mask, or the 'detector''s (MediaPipe's segmentation, as reconstruct gets it from a photo)."),
    albedo: str = typer.Option("network", "--albedo", help="Albedo the A and S renders score: 'network' (the network's own, as the paper and earlier rows) or 'photo' (what reconstruct writes: the seen side de-lit from the example's picture)."),
    device: str = typer.Option("auto", "--device", help="auto, cpu, cuda or cuda:N."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing results.json / results.md."),
) -> None:
    """Reconstruct every test example and report Chamfer, IoU, NC and SSIM/LPIPS/PSNR of
    rendered normals, shaded colour and albedo, and the roughness of the rendered normals
    (results.md, results.json, pictures/)."""
    from rich.table import Table

    from ..errors import ConfigError
    from ..eval import runner
    from ..config import FEATURE_INTERPS
    from ..eval.report import ROUGHNESS_COLUMNS, TABLE2_COLUMNS
    from ..io.checkpoints import resolve_device
    from .common import console, progress_callback

    if (data is None) == (scan is None):
        raise ConfigError("pass exactly one of --data DIR (a `phorhum synth` test set) or --scan MESH")
    if limit is not None and limit < 1:
        raise ConfigError(f"--limit {limit} must be >= 1")
    if points < 1000:
        raise ConfigError(f"--points {points} is too few for a stable Chamfer distance; use >= 1000")
    if render_size < 16:
        raise ConfigError(f"--render-size {render_size} must be >= 16")
    if feature_interp is not None and feature_interp not in FEATURE_INTERPS:
        raise ConfigError(f"--feature-interp {feature_interp!r}: choose one of {', '.join(FEATURE_INTERPS)}")
    if body not in ("fit", "true"):
        from ..errors import ConfigError

        raise ConfigError(f"--body {body!r} must be 'fit' or 'true'")
    if albedo not in ("network", "photo"):
        raise ConfigError(f"--albedo {albedo!r} must be 'network' or 'photo'")
    if matte not in runner.MATTES:
        raise ConfigError(f"--matte {matte!r} must be one of {', '.join(runner.MATTES)}")
    settings = runner.EvalSettings(resolution=resolution, n_points=points, feature_interp=feature_interp,
                                   body=body, residual=residual, silhouette=silhouette, albedo=albedo,
                                   matte=matte)
    runner.MeshConfig(resolution=resolution)  # validate before loading anything
    dev = resolve_device(device)
    if data is not None:
        examples = runner.list_examples(data)
        name, source = data.resolve().name, str(data)
    else:
        from ..eval.scan import scan_examples

        try:
            yaws = [float(y) for y in scan_yaws.split(",") if y.strip()]
        except ValueError:
            raise ConfigError(f"--scan-yaws {scan_yaws!r} must be comma-separated numbers, e.g. 0,90,180,270") from None
        if not yaws:
            raise ConfigError("--scan-yaws is empty; give at least one yaw, e.g. 0")
        examples = scan_examples(scan, unit=scan_unit, up=scan_up, yaws=yaws, size=render_size)
        name, source = scan.stem, str(scan)
    examples = examples[::stride]
    if limit is not None:
        examples = examples[:limit]
    ckpts = [str(c) for c in checkpoint] if checkpoint else [None]
    out_dir = out if out is not None else Path("eval") / name
    with progress_callback() as cb:
        record = runner.evaluate(examples, ckpts, out_dir, settings, device=dev, force=force,
                                 progress=cb, source=source)

    table = Table(title=f"phorhum evaluate ({len(examples)} examples) -> {record['out_dir']}")
    cols = TABLE2_COLUMNS + ROUGHNESS_COLUMNS
    table.add_column("checkpoint")
    for _, header, _ in cols:
        table.add_column(header)
    for b in record["checkpoints"]:
        m = b["mean"]
        table.add_row(b["tag"], *["n/a" if m.get(k) is None else f"{m[k]:.{d}f}" for k, _, d in cols])
    console.print(table)
