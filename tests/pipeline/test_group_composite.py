"""A group photo reconstructed with `--all` and put back with `composite` lands where it stood.

The group is the real photo examples/pifu_ryota.png pasted twice onto a plain background: once
large with the feet low in the frame, once small with the feet higher up — the same man farther
back on the same level floor. With the shipped body-prior network every person gets a fitted
body; the group record must place the second one farther away by the ratio the floor implies,
and compositing the group into its own photo must cover each person's true pixels.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.io.checkpoints import BODY_WEIGHTS

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
W, H = 960, 640
PEOPLE = [(120, 600, 430), (560, 470, 231)]
"""(left x, feet row, height) in pixels: heights in proportion to the feet's distance below the
horizon of a level camera (the middle row 319.5), as for two people of one height."""

pytestmark = pytest.mark.skipif(not BODY_WEIGHTS.exists(), reason="needs the shipped body-prior weights")


def _group_photo():
    import cv2

    from phorhum_cli.io.images import load_image

    img = load_image(EXAMPLES / "pifu_ryota.png")
    mask = load_image(EXAMPLES / "pifu_ryota_mask.png")[..., 0] > 127
    ys, xs = np.nonzero(mask)
    cut, cm = img[ys.min():ys.max() + 1, xs.min():xs.max() + 1], mask[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    rng = np.random.default_rng(0)
    out = np.clip(np.array([150, 160, 150]) + rng.normal(0, 5, (H, W, 3)), 0, 255).astype(np.uint8)
    truth = []
    for x, feet, h in PEOPLE:
        s = h / cut.shape[0]
        c = cv2.resize(cut, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        m = cv2.resize(cm.astype(np.uint8), None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST) > 0
        top = feet - m.shape[0]
        region = (slice(top, top + m.shape[0]), slice(x, x + m.shape[1]))
        out[region][m] = c[m]
        t = np.zeros((H, W), bool)
        t[region] = m
        truth.append(t)
    return out, truth


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    from phorhum_cli.io.images import save_png
    from phorhum_cli.pipeline import reconstruct_group

    tmp = tmp_path_factory.mktemp("group")
    img, truth = _group_photo()
    save_png(tmp / "pair.png", img)
    rec = reconstruct_group(tmp / "pair.png", tmp / "out", resolution=64, device="cpu")
    return tmp, rec, truth


def test_people_placed_by_their_fitted_bodies_on_one_floor(group):
    tmp, rec, _ = group
    assert rec["count"] == 2 and rec["ground_m"] > 0
    near, far = (p["placement"] for p in rec["people"])
    assert near["source"] == far["source"] == "fitted body"
    # the same man: similar heights once placed, within a plausible range
    assert 1.4 < near["height_m"] < 2.1 and far["height_m"] / near["height_m"] == pytest.approx(1.0, abs=0.2)
    # feet rows 600 and 470 below a horizon at 319.5: the far one is (600-319.5)/(470-319.5) = 1.86x farther
    assert far["feet"][2] / near["feet"][2] == pytest.approx((600 - 319.5) / (470 - 319.5), rel=0.1)
    assert near["feet"][1] == pytest.approx(far["feet"][1]) == pytest.approx(rec["ground_m"])
    saved = json.loads((Path(rec["out_dir"]) / "group.json").read_text())
    assert saved["people"][1]["composite"] == rec["people"][1]["composite"]


def test_composite_into_its_own_photo_puts_everyone_back(group):
    from PIL import Image

    from phorhum_cli.composite import make_group_picture

    tmp, rec, truth = group
    paths = make_group_picture(tmp / "pair.png", [rec["out_dir"]], tmp / "back.png", device="cpu")
    meta = json.loads(Path(paths["record"]).read_text())
    assert meta["group_same_photo"] is True
    for k, t in enumerate(truth):
        layer = np.asarray(Image.open(paths[f"layer{k}"]))[..., 3] > 127
        iou = (layer & t).sum() / max((layer | t).sum(), 1)
        assert iou > 0.6, (k, iou)
    # into another scene the pair keeps its order across and in depth
    paths2 = make_group_picture(EXAMPLES / "opencv_home.jpg", [rec["out_dir"]], tmp / "home.png", device="cpu")
    other = json.loads(Path(paths2["record"]).read_text())
    assert other["group_same_photo"] is False
    a, b = other["subjects"].values()
    assert a["x"] < b["x"] and b["z"] - a["z"] == pytest.approx(
        rec["people"][1]["composite"]["z"] - rec["people"][0]["composite"]["z"], rel=1e-6)
