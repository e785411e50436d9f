"""The photo's detection and landmarks in a torch-free process (``body.detection``)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.body import detection as D

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png"


def test_worker_modules_import_no_torch():
    code = ("import sys, phorhum_cli.body.detection, phorhum_cli.detect, phorhum_cli.body.landmarks, "
            "phorhum_cli.io.images, phorhum_cli.camera; print('torch' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"


def test_worker_settings_are_the_fits_and_the_shipped_networks():
    from phorhum_cli.body.fit import FitConfig
    from phorhum_cli.io.checkpoints import DEFAULT_WEIGHTS, load_model

    assert D.LANDMARK_FLIP == FitConfig.landmark_flip
    assert D.LANDMARK_BRIGHTEN == FitConfig.landmark_brighten
    assert D.CROP_MATTE == bool(load_model(DEFAULT_WEIGHTS, "cpu").cfg.input_matte)


def test_early_detection_is_the_in_process_detection():
    from phorhum_cli.body.landmarks import detect_landmarks
    from phorhum_cli.detect import crop_person
    from phorhum_cli.io.images import load_image

    with D.EarlyDetection(EXAMPLE) as early:
        got = early.result()
    assert got is not None
    image = load_image(EXAMPLE)
    want = crop_person(image, name=str(EXAMPLE), matte=True)
    assert got.image_shape == image.shape
    np.testing.assert_array_equal(got.crop.crop, want.crop)
    np.testing.assert_array_equal(got.crop.unmatted, want.unmatted)
    np.testing.assert_array_equal(got.crop.mask, want.mask)
    assert got.crop.transform == want.transform and got.crop.box == tuple(want.box)
    assert got.crop.partial == want.partial
    lm = detect_landmarks(want.landmark_crop(), str(EXAMPLE), flip=D.LANDMARK_FLIP,
                          brighten_below=D.LANDMARK_BRIGHTEN)
    np.testing.assert_allclose(got.landmarks.ndc, lm.ndc, atol=1e-6)
    np.testing.assert_allclose(got.landmarks.visibility, lm.visibility, atol=1e-6)
    np.testing.assert_allclose(got.landmarks.world, lm.world, atol=1e-6)
    assert got.landmarks.size == lm.size and got.landmarks.brightened == lm.brightened
    assert got.landmark_seconds > 0.0


def test_nothing_to_give_means_in_process(tmp_path):
    bad = tmp_path / "not_an_image.jpg"
    bad.write_text("hello")
    early = D.EarlyDetection(bad)
    assert early.result() is None  # the caller detects in-process and raises its own error
    assert not Path(early._dir).exists()  # its temporary folder is gone
    with D.EarlyDetection(EXAMPLE) as other:
        assert other.result(tmp_path / "another.png") is None  # asked about another photo
    assert not Path(other._dir).exists()


def test_fit_uses_the_early_landmarks(monkeypatch):
    """With the worker's landmarks, the fit does not run MediaPipe again."""
    from phorhum_cli.body import photo
    from phorhum_cli.body.landmarks import Landmarks

    K = 23
    lm = Landmarks(ndc=np.zeros((K, 2)), visibility=np.ones(K), world=np.zeros((K, 3)), mask=None, size=512)
    det = D.Detected(crop=None, landmarks=lm, landmark_seconds=0.25, flip=True, brighten_below=0.25,
                     matte=True, image_shape=(512, 512, 3))
    seen = {}

    def no_mediapipe(*a, **k):
        raise AssertionError("MediaPipe ran again")

    monkeypatch.setattr(photo, "detect_landmarks", no_mediapipe)
    monkeypatch.setattr(photo, "fit_body", lambda body, lm, mask, cfg, progress: seen.setdefault("lm", lm))
    out, got, t = photo.fit_crop(None, np.zeros((512, 512, 3), np.uint8), np.ones((512, 512), np.float32),
                                 detected=det)
    assert t == 0.25 and got.size == 512 and out is seen["lm"]
    # landmarks found with other settings than the fit's are found again
    other = D.Detected(crop=None, landmarks=lm, landmark_seconds=0.25, flip=False, brighten_below=0.25,
                       matte=True, image_shape=(512, 512, 3))
    with pytest.raises(AssertionError, match="MediaPipe ran again"):
        photo.fit_crop(None, np.zeros((512, 512, 3), np.uint8), None, detected=other)


def test_fit_photo_uses_the_early_crop(monkeypatch):
    """``phorhum fit`` takes the worker's crop (and passes its landmarks on) instead of detecting
    again; a crop made for another picture size is detected again."""
    from phorhum_cli.body import photo
    from phorhum_cli.detect import CropResult
    import phorhum_cli.detect as detect_pkg

    crop = CropResult(crop=np.zeros((512, 512, 3), np.uint8), box=(1.0, 2.0, 3.0, 4.0),
                      transform={"scale": 1.0, "offset": [0.0, 0.0], "window": [0, 0, 512], "size": 512},
                      mask=np.ones((512, 512), np.float32))
    det = D.Detected(crop=crop, landmarks=None, landmark_seconds=0.0, flip=True, brighten_below=0.25, matte=True,
                     image_shape=(600, 400, 3), detect_seconds=0.5)

    def no_detection(*a, **k):
        raise AssertionError("detected again")

    monkeypatch.setattr(detect_pkg, "crop_person", no_detection)
    seen = {}

    def fake_fit_crop(body, crop_rgb, mask, name, cfg, progress, transform, image_shape, detected=None):
        seen["detected"] = detected
        from types import SimpleNamespace

        return SimpleNamespace(seconds=1.0), None, 0.0

    monkeypatch.setattr(photo, "fit_crop", fake_fit_crop)
    monkeypatch.setattr(photo, "get_body", lambda device: None)
    pf = photo.fit_photo(np.zeros((600, 400, 3), np.uint8), detected=det)
    assert pf.crop_info["box"] == [1.0, 2.0, 3.0, 4.0] and pf.seconds["detect"] == 0.5
    assert seen["detected"] is det
    with pytest.raises(AssertionError, match="detected again"):
        photo.fit_photo(np.zeros((300, 400, 3), np.uint8), detected=det)


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv(D.ENV_SWITCH, "0")
    with D.EarlyDetection(EXAMPLE) as early:
        assert early._proc is None and early.result() is None
