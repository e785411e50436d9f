"""A photo's detection and landmarks in a process of their own, started before torch is loaded.

``reconstruct`` needs a photo's crop (``detect.crop_person``) and MediaPipe's landmarks on it
(``body.landmarks.detect_landmarks``) before the body fit, and neither needs torch. In one
process they ran after torch's import (~1.5-2 s on the 2-core machine) and beside the body
set-up thread, which holds the same GIL: 2 s of detection that takes ~1 s alone. Here they run
in a separate Python process (``python -m phorhum_cli.body.detection``) that the command line
starts first, on the other core, while the main process imports torch, loads the network and
builds the body; the main process then reads the result (:meth:`EarlyDetection.result`).

The result is the same computation as in-process (tests compare them). Anything unusual —
the worker fails, crashes, finds no person, or was asked for other settings than the caller's —
makes :meth:`EarlyDetection.result` return None and the caller does the work in-process as
before, so every error is raised, worded and exited on exactly as without this module.

Nothing here imports torch (``tests/body/test_detection.py`` checks the worker's modules).
"""
from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

LANDMARK_FLIP = True
"""The worker's ``detect_landmarks(flip=...)``: must equal ``FitConfig.landmark_flip`` (the fit's
default, tested) for its landmarks to be used; another setting is recomputed in-process."""
LANDMARK_BRIGHTEN = 0.25
"""The worker's ``detect_landmarks(brighten_below=...)``, ``FitConfig.landmark_brighten``'s default."""
CROP_MATTE = True
"""The worker cuts the crop matted (``input_matte`` of the shipped networks); a network that
reads unmatted crops gets its crop in-process."""

FORMAT = "phorhum-early-detection/1"

ENV_SWITCH = "PHORHUM_EARLY_DETECTION"
"""Set to 0 to detect in-process instead (the same results, ~1 s slower; for debugging and
``benchmarks/``'s before/after tables)."""


def enabled() -> bool:
    """Whether :class:`EarlyDetection` starts its process (:data:`ENV_SWITCH` is not 0)."""
    return os.environ.get(ENV_SWITCH, "1").strip() != "0"


@dataclass
class Detected:
    """What the worker found: the crop (``detect.CropResult``), the landmarks on its
    ``landmark_crop()`` (``body.landmarks.Landmarks``, or None where MediaPipe found too few:
    the caller's fit then runs them itself and raises as before), the settings they were made
    with, and their seconds in the worker."""

    crop: object
    landmarks: object | None
    landmark_seconds: float
    flip: bool
    brighten_below: float
    matte: bool
    image_shape: tuple[int, ...]
    """(H, W, 3) of the photo as the worker loaded it."""
    detect_seconds: float = 0.0
    """The worker's seconds in ``crop_person``."""


def run(image_path: str, out_path: str, matte: bool = CROP_MATTE, flip: bool = LANDMARK_FLIP,
        brighten_below: float = LANDMARK_BRIGHTEN) -> None:
    """The worker: detect, crop and find the landmarks of ``image_path``; write them to
    ``out_path`` (.npz, renamed into place when complete). Raises what detection raises."""
    from ..detect import crop_person
    from ..errors import NoPersonError
    from ..io.images import load_image
    from .landmarks import detect_landmarks

    image = load_image(image_path)
    t = time.perf_counter()
    res = crop_person(image, name=str(image_path), matte=matte)
    t_det = time.perf_counter() - t
    t = time.perf_counter()
    lm = None
    try:
        lm = detect_landmarks(res.landmark_crop(), str(image_path), flip=flip, brighten_below=brighten_below)
    except NoPersonError:  # the caller's fit finds the same and says so
        pass
    t_lm = time.perf_counter() - t
    meta = {"format": FORMAT, "image": str(image_path), "image_shape": list(image.shape),
            "box": [float(v) for v in res.box], "transform": res.transform, "full_height": float(res.full_height),
            "partial": bool(res.partial), "method": res.method, "extra": res.extra,
            "flip": bool(flip), "brighten_below": float(brighten_below), "matte": bool(matte),
            "detect_seconds": t_det, "landmark_seconds": t_lm, "landmarks": lm is not None,
            "landmarks_brightened": bool(lm.brightened) if lm is not None else False,
            "landmarks_size": int(lm.size) if lm is not None else 0}
    arrays = {"crop": res.crop}
    for key, a in (("mask", res.mask), ("unmatted", res.unmatted)):
        if a is not None:
            arrays[key] = a
    if lm is not None:
        arrays.update(lm_ndc=lm.ndc, lm_visibility=lm.visibility, lm_world=lm.world)
        if lm.mask is not None:
            arrays["lm_mask"] = lm.mask
    tmp = f"{out_path}.part.npz"
    np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, out_path)


def load(path: str | Path) -> Detected:
    """Read what :func:`run` wrote."""
    from ..detect import CropResult
    from .landmarks import Landmarks

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file")
        crop = CropResult(crop=z["crop"], box=tuple(meta["box"]), transform=meta["transform"],
                          mask=z["mask"] if "mask" in z.files else None, full_height=meta["full_height"],
                          partial=meta["partial"], method=meta["method"], extra=meta["extra"],
                          unmatted=z["unmatted"] if "unmatted" in z.files else None)
        lm = None
        if meta["landmarks"]:
            lm = Landmarks(ndc=z["lm_ndc"], visibility=z["lm_visibility"], world=z["lm_world"],
                           mask=z["lm_mask"] if "lm_mask" in z.files else None, size=meta["landmarks_size"],
                           brightened=meta["landmarks_brightened"])
    return Detected(crop=crop, landmarks=lm, landmark_seconds=float(meta["landmark_seconds"]), flip=meta["flip"],
                    brighten_below=meta["brighten_below"], matte=meta["matte"],
                    image_shape=tuple(meta["image_shape"]), detect_seconds=float(meta["detect_seconds"]))


class EarlyDetection:
    """The worker process for one photo, started now; :meth:`result` waits for it.

    ``EarlyDetection(path)`` starts ``python -m phorhum_cli.body.detection`` on ``path`` (the
    same interpreter, environment and working directory). Use it as a context manager, or call
    :meth:`close`, so that a worker whose result is never read is stopped and its file removed.
    """

    def __init__(self, image_path: str | Path):
        self.image_path = str(image_path)
        self._dir = tempfile.mkdtemp(prefix="phorhum-detect-")
        self._out = os.path.join(self._dir, "detected.npz")
        self._result: Detected | None = None
        self._done = False
        self._proc = None
        if not enabled():
            return
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "phorhum_cli.body.detection", self.image_path, self._out],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        except OSError as exc:  # no process to be had: the caller works in-process
            log.debug("early detection not started: %s", exc)

    def result(self, image_path: str | Path | None = None, timeout: float = 120.0) -> Detected | None:
        """The worker's :class:`Detected` for ``image_path`` (default: the one it was started on),
        or None when it has none to give (another image, it failed or did not finish in
        ``timeout`` seconds): the caller then detects in-process."""
        if image_path is not None and str(image_path) != self.image_path:
            return None
        if not self._done:
            self._done = True
            if self._proc is not None:
                try:
                    _, err = self._proc.communicate(timeout=timeout)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.communicate()
                    err = b"timed out"
                if err.strip():  # it said something (a fallback warning...): say it the usual way, in-process
                    log.debug("early detection not used: %s", err.decode(errors="replace")[-2000:])
                elif self._proc.returncode == 0 and os.path.exists(self._out):
                    try:
                        self._result = load(self._out)
                    except (OSError, ValueError, KeyError) as exc:
                        log.debug("early detection unreadable: %s", exc)
                else:
                    log.debug("early detection failed (%s): %s", self._proc.returncode,
                              err.decode(errors="replace")[-2000:])
            self.close()
        return self._result

    def close(self) -> None:
        """Stop the worker if it still runs and remove its files."""
        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
            self._proc.communicate()
        import shutil

        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> "EarlyDetection":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m phorhum_cli.body.detection IMAGE OUT.npz``: exit 0 with OUT written, else 1
    (the reason on stderr; the caller redoes the work in-process and reports it properly)."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m phorhum_cli.body.detection IMAGE OUT.npz", file=sys.stderr)
        return 1
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    try:
        run(argv[0], argv[1])
    except Exception as exc:  # noqa: BLE001 - any failure means "do it in-process"
        print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
