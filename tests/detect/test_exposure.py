"""A dark person brightened for MediaPipe (detect.exposure, used by detection and the landmarks)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.detect.exposure import DARK_PERSON, DARK_TARGET, brightened, person_luminance
from phorhum_cli.errors import NoPersonError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_brightened_takes_the_person_to_the_target_and_leaves_a_bright_picture_alone():
    dark = np.full((8, 8, 3), 26, np.uint8)  # luminance 0.102
    lum = person_luminance(dark, None)
    assert abs(lum - 26 / 255) < 1e-6
    out = brightened(dark, lum)
    assert abs(person_luminance(out, None) - DARK_TARGET) < 0.01
    bright = np.full((8, 8, 3), 140, np.uint8)
    assert (brightened(bright, person_luminance(bright, None)) == bright).all()  # exponent clipped at 1
    ramp = np.arange(256, dtype=np.uint8).repeat(3).reshape(16, 16, 3)
    lut = brightened(ramp, 0.05)[..., 0].ravel().astype(int)
    assert (np.diff(lut) >= 0).all() and lut[0] == 0 and lut[-1] == 255  # monotone, ends kept
    assert lut[13] > 3 * 13  # the exponent's floor, 0.25, still lifts the shadows


def test_person_luminance_is_the_masked_median_and_ignores_a_tiny_mask():
    img = np.full((40, 40, 3), 230, np.uint8)
    img[:, :16] = 20  # a dark person on the left 40 % of a bright picture
    mask = np.zeros((20, 20), np.float32)  # a matte at half the resolution
    mask[:, :8] = 0.9
    assert abs(person_luminance(img, mask) - 20 / 255) < 1e-6
    assert abs(person_luminance(img, None) - 230 / 255) < 1e-6
    tiny = np.zeros((40, 40), np.float32)
    tiny[0, :5] = 1.0  # 5 pixels say nothing: the whole picture's median
    assert abs(person_luminance(img, tiny) - 230 / 255) < 1e-6


def _dark_photo(factor: float):
    from phorhum_cli.io.images import load_image

    img = load_image(EXAMPLES / "pifu_ryota.png")
    return img, (img.astype(np.float32) * factor).astype(np.uint8)


def test_an_underexposed_photo_is_detected_like_the_photo():
    """pifu_ryota at 5 % of its exposure (person luminance ~0.025): Pose finds nobody in it as it
    is, and the person with the photo's own box once brightened."""
    pytest.importorskip("mediapipe")
    from phorhum_cli.detect import crop_person
    from phorhum_cli.detect.people import _detect_mp, _mp

    img, dark = _dark_photo(0.05)
    ref = crop_person(img, name="pifu_ryota.png")
    got = crop_person(dark, name="dark.png")
    assert np.abs(np.subtract(got.box, ref.box)).max() <= 8.0  # pixels of the 512² photo
    assert not got.partial
    inter = ((got.mask > 0.5) & (ref.mask > 0.5)).sum()
    assert inter / ((got.mask > 0.5) | (ref.mask > 0.5)).sum() > 0.8

    # without the brightened run (the bare Pose call the detector makes first) nobody is found
    from phorhum_cli.detect.people import _pose

    with _mp().solutions.pose.Pose(static_image_mode=True, enable_segmentation=True,
                                   model_complexity=1, min_detection_confidence=0.5) as pose:
        assert _pose(dark, pose)[0] is None
    assert _detect_mp(_mp(), dark, multi=False)  # ... and the detector's own path finds them


def test_landmarks_of_an_underexposed_crop_match_the_photos():
    pytest.importorskip("mediapipe")
    from phorhum_cli.body.landmarks import detect_landmarks
    from phorhum_cli.detect import crop_person

    img, _ = _dark_photo(1.0)
    crop = crop_person(img, name="pifu_ryota.png").crop
    ref = detect_landmarks(crop, "pifu_ryota", flip=True)
    dark = (crop.astype(np.float32) * 0.05).astype(np.uint8)
    assert person_luminance(dark, ref.mask) < DARK_PERSON
    with pytest.raises(NoPersonError):
        detect_landmarks(dark, "dark", flip=True)  # MediaPipe alone finds no one
    lm = detect_landmarks(dark, "dark", flip=True, brighten_below=DARK_PERSON)
    assert lm.brightened and not ref.brightened and lm.swapped().brightened  # recorded in body.json
    seen = (lm.visibility > 0.5) & (ref.visibility > 0.5)
    assert seen.sum() >= (ref.visibility > 0.5).sum() - 1
    err = np.linalg.norm(lm.pixels() - ref.pixels(), axis=1)[seen]
    assert err.mean() < 4.0 and err.max() < 10.0  # pixels of the 512² crop (measured 2.6 / 6.3)
    # a person bright enough is left to the single run: the same landmarks as without the option
    again = detect_landmarks(crop, "pifu_ryota", flip=True, brighten_below=DARK_PERSON)
    np.testing.assert_array_equal(again.ndc, ref.ndc)
    assert not again.brightened


def test_merging_two_runs_keeps_the_first_runs_labelling():
    from phorhum_cli.body.landmarks import _BLAZE_MIRROR, _merge_runs

    rng = np.random.default_rng(3)
    lm = np.concatenate([rng.uniform(0.2, 0.8, (33, 2)), rng.uniform(0.6, 0.9, (33, 1))], 1)
    lm[11:, 0] = np.where(np.arange(11, 33) % 2 == 1, 0.35, 0.65)
    wl = rng.normal(0, 0.3, (33, 3))
    b = lm.copy()
    b[:, :2] += 0.01  # agrees within FLIP_AGREE: the mean
    out, w = _merge_runs((lm, wl), (b, wl))
    np.testing.assert_allclose(out[:, :2], lm[:, :2] + 0.005, atol=1e-12)
    # the second run labelled left and right the other way round, and more visible: matched by
    # position, so the merge keeps the first run's labels
    sw = b[_BLAZE_MIRROR].copy()
    sw[:, 2] = 1.0
    out, _ = _merge_runs((lm, wl), (sw, wl[_BLAZE_MIRROR]))
    np.testing.assert_allclose(out[:, :2], lm[:, :2] + 0.005, atol=1e-12)
    # a landmark the runs disagree on comes from the more visible run
    far = b.copy()
    far[27, :2] += 0.2
    far[27, 2] = 0.95
    out, _ = _merge_runs((lm, wl), (far, wl))
    np.testing.assert_allclose(out[27], far[27], atol=1e-12)
