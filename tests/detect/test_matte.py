"""The detector's matte refined on the photo's edges (detect/matte.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.detect.matte import MatteConfig, refine_matte
from phorhum_cli.errors import ConfigError

REPO_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(int((a | b).sum()), 1))


def _scene(side: int = 256, seed: int = 0):
    """A figure (dark red body, skin-coloured head, 212 px tall at 256) on a light, noisy, graded
    background, and a detector-like matte of it: the true mask grown by 2 px and blurred (a blob)."""
    import cv2

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:side, :side] / side
    bg = np.stack([0.75 + 0.2 * xx, 0.8 - 0.1 * yy, 0.7 + 0.1 * xx * yy], -1)
    img = np.clip(bg + rng.normal(0, 0.02, bg.shape), 0, 1)
    body = ((xx - 0.5) / 0.16) ** 2 + ((yy - 0.58) / 0.34) ** 2 < 1
    head = ((xx - 0.5) / 0.07) ** 2 + ((yy - 0.17) / 0.08) ** 2 < 1
    img[body] = (0.45, 0.08, 0.1)
    img[head] = (0.85, 0.62, 0.5)
    true = body | head
    k = max(1, round(2 * side / 256))
    grown = cv2.dilate(true.astype(np.uint8), np.ones((2 * k + 1, 2 * k + 1), np.uint8)).astype(np.float32)
    matte = cv2.GaussianBlur(grown, (0, 0), 2.0 * side / 256)
    return (img * 255).astype(np.uint8), true, matte


def test_refined_matte_moves_onto_the_figure_edges():
    img, true, matte = _scene()
    before = _iou(matte > 0.5, true)
    q = refine_matte(img, matte)
    after = _iou(q > 0.5, true)
    assert q.shape == true.shape and q.dtype == np.float32 and 0.0 <= q.min() and q.max() <= 1.0
    assert before < 0.915, before  # the blob reaches past the figure all round
    assert after > before + 0.015, (before, after)  # 0.907 -> 0.927 with the default 3 px windows
    assert np.abs(q - true).mean() < 0.8 * np.abs(matte - true).mean()  # 0.021 -> 0.015
    # windows wider than the blob's spill put the edge on the figure's
    assert _iou(refine_matte(img, matte, MatteConfig(radius=0.03)) > 0.5, true) > 0.985
    # off the figure's surroundings nothing changes
    far = np.zeros_like(true)
    far[:, :20] = True
    assert np.abs(q - matte)[far].max() < 1e-6


def test_empty_or_mismatched_matte_comes_back_unchanged():
    img, _, matte = _scene()
    z = np.zeros_like(matte)
    assert np.array_equal(refine_matte(img, z), z)
    assert np.array_equal(refine_matte(img, matte, MatteConfig(enabled=False)), matte)
    assert np.array_equal(refine_matte(img[:100], matte), matte)  # not the photo's shape


def test_large_photo_is_refined_at_a_capped_resolution_with_the_same_result():
    import cv2

    img, true, matte = _scene(256)
    big = cv2.resize(img, (1024, 1024), interpolation=cv2.INTER_LINEAR)
    big_matte = cv2.resize(matte, (1024, 1024), interpolation=cv2.INTER_LINEAR)
    big_true = cv2.resize(true.astype(np.uint8), (1024, 1024), interpolation=cv2.INTER_NEAREST).astype(bool)
    full = refine_matte(big, big_matte, MatteConfig(radius=0.03, max_side=2048)) > 0.5
    capped = refine_matte(big, big_matte, MatteConfig(radius=0.03, max_side=256)) > 0.5
    assert _iou(full, big_true) > 0.97  # 0.975
    assert _iou(capped, big_true) > 0.97  # 0.975: the coefficients fitted at a quarter of the size
    assert _iou(capped, full) > 0.995  # 0.999


@pytest.mark.parametrize("kw", [{"radius": 0.0}, {"radius": 0.6}, {"eps": 0.0}, {"max_side": 10}])
def test_config_rejects_nonsense(kw):
    with pytest.raises(ConfigError):
        MatteConfig(**kw)


def test_real_photo_matte_is_closer_to_its_true_mask():
    """examples/pifu_ryota.png ships its true mask: MediaPipe's matte (> 0.5) covers 2.2 % of the
    union wrongly, the refined one 0.6 %."""
    from phorhum_cli.detect import crop_from_person
    from phorhum_cli.detect.people import detect_people
    from phorhum_cli.io.images import load_image

    img = load_image(REPO_EXAMPLES / "pifu_ryota.png")
    true = load_image(REPO_EXAMPLES / "pifu_ryota_mask.png")[..., 0] > 127
    person = detect_people(img)[0]
    q = refine_matte(img, person.mask)
    before = _iou(person.mask > 0.5, true)
    after = _iou(q > 0.5, true)
    assert before < 0.985 and after > 0.99, (before, after)
    # opaque inside: the grey hoodie against the white wall does not let the wall through
    import cv2

    inside = cv2.erode(true.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert (q[inside] < 0.9).mean() < 0.001  # 0.00003 (MediaPipe's own: 0.005)
    assert np.abs(q - true).mean() < 0.5 * np.abs(person.mask - true).mean()  # 0.00085 against 0.0040
    # the crop uses the refined matte and keeps the detector's framing
    raw = crop_from_person(img, person, matte=True, matte_cfg=MatteConfig(enabled=False))
    ref = crop_from_person(img, person, matte=True)
    assert ref.transform == raw.transform and ref.box == raw.box
    assert np.abs(ref.mask - raw.mask).max() > 0.5
