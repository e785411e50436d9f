"""``phorhum synth``: generate synthetic training/test data (PHORHUM §3.3)."""
from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def synth(
        out: Path = typer.Option(..., "--out", help="Dataset folder (created; resumed if it exists)."),
        count: int = typer.Option(..., "--count", help="Number of examples in the dataset."),
        seed: int = typer.Option(0, "--seed", help="Dataset seed (same seed -> same bytes)."),
        split: str = typer.Option("train", "--split", help="train or test (disjoint subjects and HDRIs)."),
        resolution: int = typer.Option(512, "--resolution", help="Image size in pixels."),
        workers: int = typer.Option(1, "--workers", help="Worker processes."),
        shard: str = typer.Option("0/1", "--shard", help="i/n: generate examples with index % n == i."),
        views_per_subject: int = typer.Option(None, "--views-per-subject",
                                              help="Examples per subject (default 1 for train, 5 for test)."),
        hdri_dir: Path = typer.Option(None, "--hdri-dir", help="Your own folder of .exr/.hdr environment maps (default: the CC0 set shipped in the package)."),
        preview: bool = typer.Option(False, "--preview", help="Also write DIR/preview.png."),
    ) -> None:
        """Render clothed Anny people: images, albedo, normals, SH light, labelled points."""
        import logging

        from phorhum_cli.errors import ConfigError
        from phorhum_cli.synth.config import SynthConfig
        from phorhum_cli.synth.generate import generate_dataset
        from phorhum_cli.synth.preview import write_preview

        from .common import console, progress_callback

        logging.basicConfig(level=logging.WARNING)
        try:
            si, sn = (int(x) for x in shard.split("/"))
        except ValueError:
            raise ConfigError(f"--shard must look like i/n, e.g. 0/4 (got {shard!r})") from None
        from phorhum_cli.data import HDRI_DIR

        hd = hdri_dir if hdri_dir is not None else HDRI_DIR
        vps = views_per_subject if views_per_subject is not None else (5 if split == "test" else 1)
        # Argument errors first (the config validates itself), then the environment.
        cfg = SynthConfig(out=out, count=count, seed=seed, split=split, resolution=resolution, workers=workers,
                          shard_index=si, shard_count=sn, views_per_subject=vps, hdri_dir=hd)
        if not hd.is_dir():
            raise ConfigError(f"HDRI folder {hd} does not exist: pass --hdri-dir PATH")
        if console.is_terminal:
            with progress_callback() as cb:
                written = generate_dataset(cfg, cb)
        else:  # a log file: one plain line every 30 s instead of a live bar
            import time

            t0, last = time.time(), [0.0, None]

            def cb(desc: str, done: int, total: int) -> None:
                now = time.time()
                if last[1] is None:
                    last[1] = done
                if now - last[0] >= 30 or done == total:
                    rate = (done - last[1]) / max(now - t0, 1e-9)
                    eta = (total - done) / rate if rate > 0 else float("nan")
                    console.print(f"{desc}: {done}/{total} examples, {rate:.2f} ex/s, eta {eta / 60:.1f} min")
                    last[0] = now

            written = generate_dataset(cfg, cb)
        console.print(f"synth: wrote {len(written)} examples to {out}")
        if preview:
            console.print(f"preview: {write_preview(out)}")
