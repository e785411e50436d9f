"""Group photos: every person found, one mask each, also when people touch or overlap.

The group images are composites of the real photo examples/pifu_ryota.png (its true mask ships
beside it), scaled, mirrored and pasted side by side on a noisy background so that neighbours
overlap by 10-40 % of a person's width: the true mask of everyone, occlusions included, is known.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.detect import group as G
from phorhum_cli.errors import ConfigError, NoPersonError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

pytestmark = pytest.mark.skipif(not G.available(), reason="needs ai-edge-litert and mediapipe's models")

# (width, height, person heights in px, overlap with the left neighbour as a share of the
# person's width, seed, which neighbour is in front)
GROUPS = [
    (1280, 720, [520, 560, 500, 540], [0, 0.1, 0.25, 0.4], 1, "right"),
    (1280, 720, [480, 500, 520, 470, 500], [0, 0.2, 0.3, 0.15, 0.35], 2, "left"),
    (1600, 900, [600, 640, 620, 580, 610], [0, 0.4, 0.1, 0.3, 0.2], 3, "right"),
    (1920, 1080, [700, 660, 720, 680, 640, 700], [0, 0.25, 0.35, 0.1, 0.4, 0.2], 4, "left"),
    (1024, 768, [600, 560, 620], [0, 0.3, 0.4], 5, "right"),
]
CORE = [0, 11, 12, 23, 24, 25, 26, 27, 28]
"""Nose, shoulders, hips, knees, ankles: a hand may hide behind a neighbour, these may not."""


def _cutout():
    import cv2

    from phorhum_cli.io.images import load_image

    img = load_image(EXAMPLES / "pifu_ryota.png")
    mask = load_image(EXAMPLES / "pifu_ryota_mask.png")[..., 0] > 127
    ys, xs = np.nonzero(mask)
    p = 8
    x0, x1, y0, y1 = xs.min() - p, xs.max() + 1 + p, ys.min() - p, ys.max() + 1 + p
    return img[y0:y1, x0:x1], mask[y0:y1, x0:x1], p, cv2


def compose_group(W, H, heights, overlaps, seed=0, front="right", bottom=20):
    """Paste people side by side: -> (image (H, W, 3) uint8, visible true masks, whole true masks)."""
    cut, cmask, pad, cv2 = _cutout()
    rng = np.random.default_rng(seed)
    img = np.clip(np.array([90, 120, 140]) + rng.normal(0, 6, (H, W, 3)), 0, 255).astype(np.uint8)
    placed, x = [], 40
    for k, (h, ov) in enumerate(zip(heights, overlaps)):
        s = h / (cut.shape[0] - 2 * pad)
        c = cv2.resize(cut, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        m = cv2.resize(cmask.astype(np.uint8), None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST) > 0
        if k % 2:
            c, m = c[:, ::-1], m[:, ::-1]
        body_w = int((m.any(0)).sum())
        x -= int(ov * body_w)
        top = H - m.shape[0] - bottom - int(rng.integers(0, 30))
        placed.append((x, top, c, m))
        x += m.shape[1] - 2 * int(pad * s)
    label = np.full((H, W), -1)
    whole = []
    for k in (range(len(placed)) if front == "right" else reversed(range(len(placed)))):
        x, top, c, m = placed[k]
        region = (slice(top, top + m.shape[0]), slice(x, x + m.shape[1]))
        img[region][m] = c[m]
        label[region][m] = k
    for x, top, c, m in placed:
        w = np.zeros((H, W), bool)
        w[top:top + m.shape[0], x:x + m.shape[1]] = m
        whole.append(w)
    return img, [label == k for k in range(len(placed))], whole


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


@pytest.fixture(scope="module")
def groups():
    out = []
    for W, H, heights, overlaps, seed, front in GROUPS:
        img, visible, whole = compose_group(W, H, heights, overlaps, seed, front)
        out.append((img, visible, whole, G.detect_group(img)))
    return out


def _match(people, visible):
    """For each true person, the detection whose mask overlaps it best: -> (index or None, IoU)."""
    res = []
    for t in visible:
        ious = [_iou(p.mask > 0.5, t) for p in people]
        k = int(np.argmax(ious)) if ious else None
        res.append((k, ious[k] if ious else 0.0))
    return res


def test_every_person_found_with_own_mask(groups):
    total = hits = 0
    worst = 1.0
    for img, visible, whole, res in groups:
        m = _match(res.people, visible)
        total += len(visible)
        ks = [k for k, iou in m if iou >= 0.5]
        hits += len(set(ks))
        worst = min(worst, *(iou for _, iou in m))
        assert len(res.people) == len(visible), [s.reason for s in res.skipped]
        assert not res.skipped  # nothing in these photos is small, cut or faint
        # Left to right, as the result folders are numbered.
        xs = [0.5 * (p.box[0] + p.box[2]) for p in res.people]
        assert xs == sorted(xs)
    assert total >= 20
    assert hits / total >= 0.95  # measured 23 / 23
    assert worst >= 0.8  # each person's mask against their visible true mask; measured min 0.83


def test_no_detection_holds_two_people(groups):
    import cv2

    for img, visible, whole, res in groups:
        H, W = img.shape[:2]
        grown = [cv2.dilate(w.astype(np.uint8), np.ones((15, 15), np.uint8)) > 0 for w in whole]
        for p in res.people:
            lm = p.landmarks[CORE]
            xy = np.round(lm[lm[:, 3] > 0.5, :2]).astype(int)
            xy = xy[(xy[:, 0] >= 0) & (xy[:, 0] < W) & (xy[:, 1] >= 0) & (xy[:, 1] < H)]
            assert len(xy) >= 5
            on = [int(g[xy[:, 1], xy[:, 0]].sum()) for g in grown]
            # Every seen core landmark lies on one and the same person.
            assert max(on) == len(xy), on
            # And the mask is that person's: almost nothing of it lies on anyone else.
            k = int(np.argmax(on))
            m = p.mask > 0.5
            assert (m & ~grown[k]).sum() < 0.03 * m.sum()


def test_masks_are_disjoint(groups):
    for img, visible, whole, res in groups:
        stack = np.stack([p.mask > 0 for p in res.people])
        assert stack.sum(0).max() == 1


def test_too_small_person_skipped_with_reason():
    img, visible, _ = compose_group(1280, 720, [560, 340, 540], [0, -0.1, -0.1], seed=7)
    res = G.detect_group(img, G.GroupConfig(min_height=380))
    assert len(res.people) == 2
    assert len(res.skipped) == 1 and res.skipped[0].reason.startswith("too small: 340 px tall")
    assert "--min-height 380" in res.skipped[0].reason
    # Without the threshold the small one is found too, in the middle.
    res = G.detect_group(img, G.GroupConfig(min_height=100))
    assert len(res.people) == 3 and abs(res.people[1].box[3] - res.people[1].box[1] - 340) < 10


def test_person_cut_by_border_skipped_with_reason():
    img, _, whole = compose_group(1400, 720, [560, 540, 560], [0, -0.1, -0.1], seed=7)
    right = int(np.nonzero(whole[2].any(0))[0].max())
    img = np.ascontiguousarray(img[:, :right - 80])  # the right-hand person's arm leaves the photo
    assert len(G.detect_group(img).people) == 3  # the default keeps someone mostly inside
    res = G.detect_group(img, G.GroupConfig(min_visible=0.99))
    assert len(res.people) == 2 and len(res.skipped) == 1
    assert res.skipped[0].reason.startswith("cut by the image border") and "--min-visible 0.99" in res.skipped[0].reason
    assert res.skipped[0].box[2] > right - 300


def test_thresholds_validated_and_nobody_named():
    from phorhum_cli.detect import crop_group

    with pytest.raises(ConfigError, match="--min-score"):
        G.GroupConfig(min_score=1.5)
    with pytest.raises(ConfigError, match="--min-visible"):
        G.GroupConfig(min_visible=-0.1)
    img, _, _ = compose_group(1280, 720, [520, 540], [0, 0.2], seed=3)
    with pytest.raises(NoPersonError, match=r"pair.png: no person found \(2 skipped: too small"):
        crop_group(img, name="pair.png", config=G.GroupConfig(min_height=1000))


def test_anchors_are_blazepose_ssd():
    a = G.ssd_anchors()
    assert a.shape == (2254, 2)
    # 28 x 28 cells of stride 8, 2 anchors each, first cell centre at (0.5 / 28, 0.5 / 28).
    assert np.allclose(a[0], [0.5 / 28, 0.5 / 28]) and np.allclose(a[1], a[0])
    assert np.allclose(a[1567], [27.5 / 28, 27.5 / 28])
    # Then 14 x 14 x 2 and 7 x 7 x 6.
    assert np.allclose(a[1568], [0.5 / 14, 0.5 / 14]) and np.allclose(a[-1], [6.5 / 7, 6.5 / 7])


def test_weighted_nms_merges_overlaps():
    d = np.zeros((3, 12))
    d[0, :4], d[1, :4], d[2, :4] = [0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60]
    s, m = G.weighted_nms(np.array([0.9, 0.3, 0.8]), d)
    assert np.allclose(s, [0.9, 0.8])
    assert np.isclose(m[0, 0], 0.3 / 1.2)  # score-weighted mean of 0 and 1


def test_detect_cli_all_reports_count_and_skips(tmp_path):
    import json

    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app
    from phorhum_cli.io.images import save_png

    img, _, _ = compose_group(1280, 720, [560, 340, 540], [0, -0.1, -0.1], seed=7)
    save_png(tmp_path / "trio.png", img)
    r = CliRunner().invoke(app, ["detect", str(tmp_path / "trio.png"), "--all", "--min-height", "380",
                                 "-o", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert "found 2 people, skipped 1" in r.output and "too small" in r.output
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == [f"trio_person{i}{s}" for i in range(2) for s in (".json", ".png", "_mask.png")]
    boxes = [json.loads((tmp_path / "out" / f"trio_person{i}.json").read_text())["box"] for i in range(2)]
    assert boxes[0][0] < boxes[1][0]
    # A bad threshold: one line on stderr, exit code 2 (through the console entry point).
    import os
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "phorhum_cli", "detect", str(tmp_path / "trio.png"), "--all",
                        "--min-score", "2", "-o", str(tmp_path / "bad")], capture_output=True, text=True,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 2 and r.stderr.strip() == "error: --min-score 2.0 must be in [0, 1]"


def test_reconstruct_all_one_result_per_person(tmp_path, tiny_checkpoint):
    import json
    import os
    import subprocess
    import sys

    from phorhum_cli.io.images import save_png

    img, _, _ = compose_group(1024, 576, [420, 400, 430], [0, 0.2, 0.3], seed=2)
    save_png(tmp_path / "trio.png", img)
    cmd = [sys.executable, "-m", "phorhum_cli", "reconstruct", str(tmp_path / "trio.png"), "--all",
           "-c", str(tiny_checkpoint), "-r", "32", "-o", str(tmp_path / "out")]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "out"
    assert sorted(p.name for p in out.iterdir()) == ["trio_group", "trio_person0", "trio_person1", "trio_person2"]
    grp = json.loads((out / "trio_group" / "group.json").read_text())
    assert grp["format"] == "phorhum-group/1" and grp["count"] == 3 and grp["skipped"] == []
    xs = [0.5 * (p["box"][0] + p["box"][2]) for p in grp["people"]]
    assert xs == sorted(xs)
    for i, p in enumerate(grp["people"]):
        assert p["result"] == f"trio_person{i}"
        assert (out / "trio_group" / p["mask"]).is_file() and p["transform"]["size"] == 512
        rec = json.loads((out / p["result"] / "result.json").read_text())
        assert rec["stats"]["faces"] > 100 and Path(rec["image"]) == out / "trio_group" / p["crop"]
        # placed in the photo's camera (the tiny network has no body prior: nominal distance)
        assert p["placement"]["source"].startswith("nominal") and set(p["composite"]) == {"x", "z", "yaw", "scale"}
    assert grp["camera"]["fov_y_deg"] == pytest.approx(43.6, abs=0.1) and grp["ground_m"] > 0
    feet_x = [p["composite"]["x"] for p in grp["people"]]
    assert feet_x == sorted(feet_x)
    # A second run keeps every result unless --overwrite.
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "--overwrite" in r.stderr


def test_a_dark_group_photo_is_looked_at_brightened():
    """The first group at 5 % of its exposure: before, nobody was found (one of four lost at
    10 %); brightened for the detector, everyone is, with their masks as in the photo."""
    W, H, heights, overlaps, seed, front = GROUPS[0]
    img, visible, _ = compose_group(W, H, heights, overlaps, seed, front)
    dark = (img.astype(np.float32) * 0.05).astype(np.uint8)
    res = G.detect_group(dark)
    assert len(res.people) == len(heights)
    matched = _match(res.people, visible)
    assert sorted(k for k, _ in matched) == list(range(len(heights)))  # one detection each
    assert min(iou for _, iou in matched) > 0.8


def test_a_group_persons_landmark_crop_has_the_neighbours_whitened():
    """The crop the body fit reads for one person of a group is the photo as taken, but for the
    other people, whitened where this person does not cover them: MediaPipe's single-person model
    must not take a neighbour's limbs."""
    from phorhum_cli.detect import crop_from_person, crop_group

    img, visible, _ = compose_group(1280, 720, [520, 560], [0, 0.25], seed=1)
    crops, _ = crop_group(img, name="pair.png", matte=True)
    people = G.detect_group(img).people
    assert len(crops) == 2 == len(people)
    for i, c in enumerate(crops):
        alone = crop_from_person(img, people[i], matte=True).unmatted  # no one whitened
        lm = c.landmark_crop()
        assert lm is c.unmatted and lm.shape == alone.shape
        changed = np.abs(lm.astype(int) - alone).max(-1) > 8
        assert changed.mean() > 0.02  # the neighbour's part of the crop
        assert lm[changed].min(-1).mean() > 230  # is white
        own = c.mask > 0.99
        assert changed[own].mean() < 0.01  # and the person's own pixels are untouched
