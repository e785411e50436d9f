"""Bodies fitted to a generated dataset's own pictures, for training on the fitter's real errors.

The body-conditioned field is trained around each example's true body perturbed the way the
fitter errs on average (:mod:`.perturb`: per bone, a bias and a spread). The fitter's real
errors are not independent per bone: they follow the picture (a far leg MediaPipe puts onto the
near one, an arm the landmarks cannot place in depth). ICON's lesson is to train on the bodies
the network will see, so :func:`fit_dataset` fits every ``stride``-th example of a
``phorhum synth`` dataset exactly as ``reconstruct`` fits a photo (MediaPipe on the picture at
512², then :func:`~phorhum_cli.body.fit.fit_body`) and stores the fit beside the example::

    shard-000/ex-000123.npz  ->  shard-000/ex-000123.fit.json

(format ``phorhum-dataset-fit/1``: the ``phorhum-body/1`` parameters, ``converged``, the mean
keypoint residual, seconds; or ``failed`` with the reason when MediaPipe finds nobody).
Training uses a converged fit instead of the perturbed true body for a share of its draws
(``TrainConfig.fitted_body_share``); examples without one keep the perturbed true body.

With ``mattes`` it also stores MediaPipe's soft matte of the picture, found as ``reconstruct``
finds a photo's (``shard-000/ex-000123.matte.png``, 8-bit, the picture's size; none where
MediaPipe finds nobody): training mattes a share of its inputs with it instead of the render's
exact mask (``TrainConfig.detector_matte_share``), as a photo is matted.
"""
from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

from ..errors import ConfigError, DatasetError
from .params import BodyParams

log = logging.getLogger(__name__)

FIT_FORMAT = "phorhum-dataset-fit/1"
FIT_SUFFIX = ".fit.json"
MATTE_SUFFIX = ".matte.png"


def fit_path(example: str | Path) -> Path:
    """Where the fit of ``shard-*/ex-*.npz`` is stored (``ex-*.fit.json`` beside it)."""
    p = Path(example)
    return p.with_name(p.stem + FIT_SUFFIX)


def matte_path(example: str | Path) -> Path:
    """Where the detector matte of ``shard-*/ex-*.npz`` is stored (``ex-*.matte.png`` beside it)."""
    p = Path(example)
    return p.with_name(p.stem + MATTE_SUFFIX)


def read_matte(example: str | Path, side: int):
    """The stored detector matte of an example as (side, side) float32 in [0, 1], or None (none
    stored). An unreadable or wrongly sized file raises DatasetError naming it."""
    path = matte_path(example)
    if not path.exists():
        return None
    import cv2
    import numpy as np

    m = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if m is None or m.shape != (side, side):
        raise DatasetError(f"{path}: unreadable detector matte (expected a {side}x{side} grey PNG); delete it and "
                           "rerun `phorhum fit-dataset --mattes`")
    return m.astype(np.float32) / 255.0


def _write_matte(path: Path, matte) -> None:
    """Write a (R, R) matte in [0, 1] to ``path`` as an 8-bit PNG, atomically."""
    import cv2
    import numpy as np

    _, buf = cv2.imencode(".png", (np.clip(matte, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))
    _write_bytes(path, buf.tobytes())


def read_fit(example: str | Path) -> BodyParams | None:
    """The converged fitted body of an example, or None (no fit stored, fit failed or did not
    converge). A malformed file raises DatasetError naming it."""
    path = fit_path(example)
    if not path.exists():
        return None
    try:
        rec = json.loads(path.read_text())
        if rec.get("format") != FIT_FORMAT:
            raise ValueError(f"format {rec.get('format')!r} is not {FIT_FORMAT}")
        if rec.get("failed") or not rec.get("converged", False):
            return None
        return BodyParams.from_json(rec["params"], str(path))
    except (OSError, ValueError, KeyError, TypeError, ConfigError) as exc:
        raise DatasetError(f"{path}: unreadable dataset fit ({exc}); delete it and rerun "
                           "`phorhum fit-dataset`") from None


def _write_json(path: Path, rec: dict) -> None:
    """Write ``rec`` to ``path`` atomically (a temporary file beside it, then renamed)."""
    _write_bytes(path, json.dumps(rec, indent=1).encode())


def _write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (a temporary file beside it, then renamed): the
    fits and mattes stored beside a dataset's examples."""
    from ..errors import OutputError
    from ..io.atomic import mkstemp

    try:
        fd, tmp = mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {path} ({exc.strerror or exc}); the fits are stored beside the "
                          "examples: make the dataset folder writable or fit a writable copy") from None


def fit_dataset(body, data_dir: str | Path, stride: int = 1, offset: int = 0, limit: int | None = None,
                overwrite: bool = False, cfg=None, progress=None, mattes: bool = False) -> dict:
    """Fit the body of every ``stride``-th example (from ``offset``) of a dataset folder.

    Examples that already have a fit are skipped unless ``overwrite``. Returns counts:
    ``fitted``, ``converged``, ``failed`` (no landmarks), ``skipped`` (already fitted), and
    ``seconds``; with ``mattes`` also ``mattes`` (detector mattes written) and ``no_matte``
    (pictures where MediaPipe finds nobody), an existing matte kept unless ``overwrite``.
    """
    import cv2

    from ..errors import NoPersonError
    from ..synth.dataset import load_example
    from .evaluate import CROP  # the picture's side before MediaPipe, as the fit benchmark uses it
    from .fit import FitConfig
    from .photo import fit_crop

    cfg = cfg or FitConfig()
    if stride < 1 or offset < 0:
        raise ConfigError(f"--stride {stride} must be >= 1 and --offset {offset} >= 0")
    d = Path(data_dir)
    if not (d / "dataset.json").exists():
        raise DatasetError(f"{d} is not a phorhum dataset (no dataset.json); create one with `phorhum synth`")
    files = sorted(d.glob("shard-*/ex-*.npz"))[offset::stride]
    if limit is not None:
        files = files[:limit]
    counts = {"examples": len(files), "fitted": 0, "converged": 0, "failed": 0, "skipped": 0}
    if mattes:
        from ..detect.people import detector_matte

        counts.update(mattes=0, no_matte=0)
    t0 = time.perf_counter()
    for i, f in enumerate(files):
        out = fit_path(f)
        ex = None
        if mattes and (overwrite or not matte_path(f).exists()):
            ex = load_example(f)
            m = detector_matte(ex["image"])
            if m is None:
                counts["no_matte"] += 1
            else:
                _write_matte(matte_path(f), m)
                counts["mattes"] += 1
        if out.exists() and not overwrite:
            counts["skipped"] += 1
        else:
            ex = ex if ex is not None else load_example(f)
            img = cv2.resize(ex["image"], (CROP, CROP), interpolation=cv2.INTER_LINEAR)
            t = time.perf_counter()
            try:
                fit, _, _ = fit_crop(body, img, None, f.name, cfg)
            except NoPersonError as exc:
                _write_json(out, {"format": FIT_FORMAT, "example": f.name, "failed": str(exc)})
                counts["failed"] += 1
            else:
                _write_json(out, {"format": FIT_FORMAT, "example": f.name, "params": fit.params.to_json(),
                                  "converged": bool(fit.converged),
                                  "mean_residual_px": round(float(fit.mean_residual_px), 3),
                                  "seconds": round(time.perf_counter() - t, 3)})
                counts["fitted"] += 1
                counts["converged"] += int(fit.converged)
        if progress is not None:
            progress("fit-dataset", i + 1, len(files))
    counts["seconds"] = round(time.perf_counter() - t0, 1)
    return counts
