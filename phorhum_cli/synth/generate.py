"""Writing a synthetic dataset to disk: sharding, resume, worker processes."""
from __future__ import annotations

import io
import json
import logging
import os
import zipfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

from phorhum_cli import camera
from phorhum_cli.errors import OutputError

from .config import FORMAT, SynthConfig

log = logging.getLogger(__name__)

ProgressFn = Callable[[str, int, int], None]


def example_path(out: Path, index: int, shard_size: int = 1000) -> Path:
    """Return DIR/shard-XXXX/ex-XXXXXX.npz of example ``index``."""
    return Path(out) / f"shard-{index // shard_size:04d}" / f"ex-{index:06d}.npz"


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write a compressed .npz byte-for-byte deterministically (fixed zip timestamps), via a
    temporary file and os.replace so a killed run never leaves a half-written example."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.lib.format.write_array(b, np.asanyarray(arrays[name]), allow_pickle=False)
            zf.writestr(info, b.getvalue())
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(buf.getvalue())
    os.replace(tmp, path)


def dataset_header(cfg: SynthConfig, hdris: list[str]) -> dict:
    return {"format": FORMAT, "split": cfg.split, "seed": cfg.seed, "resolution": cfg.resolution,
            "count": cfg.count, "views_per_subject": cfg.views_per_subject, "hdris": hdris,
            "points": {"surface": cfg.n_surface, "near": cfg.n_near, "uniform": cfg.n_uniform,
                       "near_sigmas": list(cfg.near_sigmas)},
            "shard_size": cfg.shard_size,
            "camera": {"focal": camera.FOCAL, "subject_distance": camera.SUBJECT_DISTANCE,
                       "subject_height_fraction": camera.SUBJECT_HEIGHT_FRACTION,
                       "box_center": list(camera.BOX_CENTER), "box_half": list(camera.BOX_HALF),
                       "convention": "x right, y down, z forward; u = focal x / z in [-1, 1]"}}


_KEYS = ("format", "split", "seed", "resolution", "views_per_subject", "points", "shard_size")


def prepare_output(cfg: SynthConfig, hdris: list[str]) -> Path:
    """Create the dataset folder and dataset.json (or check an existing one matches)."""
    out = Path(cfg.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to {out}: {exc.strerror or exc}; choose another --out") from None
    head = dataset_header(cfg, hdris)
    js = out / "dataset.json"
    if js.exists():
        try:
            old = json.loads(js.read_text())
        except (OSError, ValueError):
            raise OutputError(f"{js} exists but is not a phorhum dataset header; remove it or pick another --out") from None
        diff = [k for k in _KEYS if old.get(k) != head.get(k)]
        if diff:
            raise OutputError(f"{out} holds a dataset made with other settings ({', '.join(diff)}); "
                              "use another --out or delete it")
        head["count"] = max(int(old.get("count", 0)), cfg.count)
    tmp = js.with_name(f"dataset.json.tmp{os.getpid()}")
    tmp.write_text(json.dumps(head, indent=1))
    os.replace(tmp, js)
    return out


def pending_indices(cfg: SynthConfig) -> list[int]:
    """Return this shard's example indices whose file does not exist yet (removing stale
    temporary files of killed runs)."""
    todo = []
    for i in range(cfg.shard_index, cfg.count, cfg.shard_count):
        p = example_path(cfg.out, i, cfg.shard_size)
        if not p.exists():
            todo.append(i)
    for d in Path(cfg.out).glob("shard-*"):
        for tmp in d.glob("*.tmp*"):
            try:
                tmp.unlink()
            except OSError:
                pass
    return todo


# --- worker side --------------------------------------------------------------------------
_state: dict = {}


def _init_worker(cfg_dict: dict) -> None:
    from .example import Lights
    from .subject import Rig

    cfg = SynthConfig(**cfg_dict)
    _state.update(cfg=cfg, rig=Rig(), lights=Lights(cfg))


def _run_group(indices: list[int]) -> list[int]:
    """Generate a group of examples of one subject, reusing the subject between views."""
    from .example import make_example

    cfg, rig, lights = _state["cfg"], _state["rig"], _state["lights"]
    subject = None
    done = []
    for i in indices:
        p = example_path(cfg.out, i, cfg.shard_size)
        p.parent.mkdir(parents=True, exist_ok=True)
        if subject is None:
            from .example import make_subject

            subject = make_subject(cfg, rig, i // cfg.views_per_subject)
        ex = make_example(cfg, rig, lights, i, subject=subject)
        write_npz(p, ex)
        done.append(i)
    return done


def generate_dataset(cfg: SynthConfig, progress: ProgressFn | None = None) -> list[int]:
    """Generate the missing examples of ``cfg`` (this shard); return the indices written."""
    from .example import Lights

    lights = Lights(cfg)
    prepare_output(cfg, [p.name for p in lights.paths])
    todo = pending_indices(cfg)
    total = len(range(cfg.shard_index, cfg.count, cfg.shard_count))
    done_n = total - len(todo)
    log.info("synth: %d of %d examples already present, %d to go", done_n, total, len(todo))
    groups: dict[int, list[int]] = {}
    for i in todo:
        groups.setdefault(i // cfg.views_per_subject, []).append(i)
    written: list[int] = []
    if progress:
        progress("synth", done_n, total)
    cfg_dict = asdict(cfg)
    if cfg.workers == 1:
        _init_worker(cfg_dict)
        for g in groups.values():
            written += _run_group(g)
            if progress:
                progress("synth", done_n + len(written), total)
    else:
        with ProcessPoolExecutor(cfg.workers, initializer=_init_worker, initargs=(cfg_dict,)) as pool:
            for res in pool.map(_run_group, list(groups.values())):
                written += res
                if progress:
                    progress("synth", done_n + len(written), total)
    return written
