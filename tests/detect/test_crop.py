"""Detection on real photos and training-like framing of a generated subject."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phorhum_cli import camera
from phorhum_cli.detect import Person, crop_from_person, crop_person
from phorhum_cli.errors import NoPersonError

REPO_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _photo(name: str) -> Path:
    p = REPO_EXAMPLES / name
    assert p.exists(), f"{p} is missing: examples/ ships the photos the tests use"
    return p


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    area = lambda r: (r[2] - r[0]) * (r[3] - r[1])  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def _box(mask: np.ndarray):
    ys, xs = np.nonzero(mask)
    return xs.min(), ys.min(), xs.max() + 1, ys.max() + 1


def test_finds_person_in_pifu_photo_with_true_box():
    from phorhum_cli.io.images import load_image

    img = load_image(_photo("pifu_ryota.png"))
    true = _box(load_image(_photo("pifu_ryota_mask.png"))[..., 0] > 127)
    r = crop_person(img, name="pifu_ryota.png")
    assert _iou(r.box, true) >= 0.7
    assert not r.partial
    assert r.crop.shape == (512, 512, 3) and r.crop.dtype == np.uint8
    # The crop's silhouette fills the training share of the height, centred.
    cb = _box(r.mask > 0.5)
    assert abs((cb[3] - cb[1]) / 512 - camera.SUBJECT_HEIGHT_FRACTION) < 0.05
    assert abs(0.5 * (cb[1] + cb[3]) / 512 - 0.5) < 0.05
    # transform maps the original box onto the crop box.
    s, (ox, oy) = r.transform["scale"], r.transform["offset"]
    mapped = (r.box[0] * s + ox, r.box[1] * s + oy, r.box[2] * s + ox, r.box[3] * s + oy)
    assert _iou(mapped, cb) > 0.9


def test_finds_astronaut_upper_body_and_estimates_full_height():
    from phorhum_cli.io.images import load_image

    img = load_image(_photo("skimage_astronaut.png"))
    r = crop_person(img, name="astronaut")
    x0, y0, x1, y1 = r.box
    assert x1 - x0 > 150 and y1 - y0 > 300  # she fills most of the photo
    assert r.partial and r.full_height > 1.5 * (y1 - y0)
    # Her head top sits where a full-height person's would: the top margin of training.
    top = y0 * r.transform["scale"] + r.transform["offset"][1]
    assert abs(top / 512 - 0.5 * (1 - camera.SUBJECT_HEIGHT_FRACTION)) < 0.02


def test_no_person_raises_naming_file():
    img = np.full((200, 200, 3), 200, np.uint8)
    with pytest.raises(NoPersonError, match="blank.png"):
        crop_person(img, name="blank.png")


def _humanoid(height: float = 1.75):
    """Boxes for legs, torso, arms and a sphere head; feet at y = +height/2 (y points down)."""
    import trimesh

    h = height
    parts = [
        trimesh.creation.box([0.14, 0.47 * h, 0.16]).apply_translation([-0.09, 0.5 * h - 0.235 * h, 0]),
        trimesh.creation.box([0.14, 0.47 * h, 0.16]).apply_translation([0.09, 0.5 * h - 0.235 * h, 0]),
        trimesh.creation.box([0.38, 0.36 * h, 0.22]).apply_translation([0, 0.5 * h - 0.47 * h - 0.18 * h, 0]),
        trimesh.creation.box([0.09, 0.34 * h, 0.1]).apply_translation([-0.25, 0.5 * h - 0.64 * h, 0]),
        trimesh.creation.box([0.09, 0.34 * h, 0.1]).apply_translation([0.25, 0.5 * h - 0.64 * h, 0]),
        trimesh.creation.icosphere(3, radius=0.085 * h).apply_translation([0, -0.5 * h + 0.085 * h, 0]),
    ]
    return trimesh.util.concatenate(parts)


def test_generated_subject_at_training_distance_fills_training_share():
    from phorhum_cli.render.mesh_render import render_mesh

    m = _humanoid().apply_translation([0, 0, camera.SUBJECT_DISTANCE])
    _, mask = render_mesh(m.vertices, m.faces, np.ones((len(m.vertices), 3)), 256, 256)
    b = _box(mask)
    assert abs((b[3] - b[1]) / 256 - camera.SUBJECT_HEIGHT_FRACTION) < 0.05


def test_crop_of_off_centre_subject_places_it_like_training():
    from phorhum_cli.render.mesh_render import render_mesh

    # Farther and to the side in a wide photo: the crop must undo both.
    m = _humanoid().apply_translation([0.6, -0.1, 4.5])
    col, mask = render_mesh(m.vertices, m.faces, np.full((len(m.vertices), 3), 0.6), 300, 480)
    img = np.where(mask[..., None], col * 255, 30).astype(np.uint8)
    person = Person(box=tuple(float(v) for v in _box(mask)), score=1.0, mask=mask.astype(np.float32),
                    method="test")
    r = crop_from_person(img, person, size=256)
    cb = _box(r.mask > 0.5)
    assert abs((cb[3] - cb[1]) / 256 - camera.SUBJECT_HEIGHT_FRACTION) < 0.05
    assert abs(0.5 * (cb[0] + cb[2]) / 256 - 0.5) < 0.03
    assert abs(0.5 * (cb[1] + cb[3]) / 256 - 0.5) < 0.03
    # The same numbers through synth's framing definition, when it is there.
    framing = pytest.importorskip("phorhum_cli.synth.framing")
    frac, centre = framing.framing_of_mask(r.mask > 0.5)
    assert abs(frac - camera.SUBJECT_HEIGHT_FRACTION) < 0.05 and np.abs(centre).max() < 0.06
    # Padding uses the photo's background colour, not black or white.
    assert abs(int(r.crop[0, 0, 0]) - 30) <= 2


def test_all_finds_two_people_side_by_side():
    from phorhum_cli.detect import crop_people
    from phorhum_cli.io.images import load_image

    one = load_image(_photo("pifu_ryota.png"))
    two = np.concatenate([one, one[:, ::-1]], axis=1)  # (512, 1024, 3)
    res = crop_people(two, name="pair", all_people=True)
    assert len(res) == 2
    centres = sorted(0.5 * (r.box[0] + r.box[2]) for r in res)
    assert centres[0] < 512 < centres[1]


def test_detect_cli_writes_crop_and_json(tmp_path):
    import json

    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    r = CliRunner().invoke(app, ["detect", str(_photo("pifu_ryota.png")), "-o", str(tmp_path), "--matte"])
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "pifu_ryota_crop.json").read_text())
    assert meta["format"] == "phorhum-crop/1" and len(meta["box"]) == 4 and meta["transform"]["size"] == 512
    from PIL import Image
    crop = np.asarray(Image.open(tmp_path / "pifu_ryota_crop.png"))
    assert crop.shape == (512, 512, 3) and (crop[:8, :8] == 255).all()  # matte: white background
    # the crops are there now: a second run refuses (OutputError, nothing rewritten) unless asked
    stamp = {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()}
    r = CliRunner().invoke(app, ["detect", str(_photo("pifu_ryota.png")), "-o", str(tmp_path)])
    # (CliRunner sees the typed error; phorhum's entry point turns it into one line and exit 2)
    assert type(r.exception).__name__ == "OutputError" and "pifu_ryota_crop.png already exists; pass --overwrite" in str(r.exception), r.output
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.iterdir()} == stamp
    r = CliRunner().invoke(app, ["detect", str(_photo("pifu_ryota.png")), "-o", str(tmp_path), "--overwrite"])
    assert r.exit_code == 0, r.output


def test_detect_cli_no_person_exit_2(tmp_path):
    import subprocess
    import sys

    from PIL import Image

    p = tmp_path / "wall.png"
    Image.fromarray(np.full((128, 128, 3), 180, np.uint8)).save(p)
    r = subprocess.run([sys.executable, "-c", "from phorhum_cli.cli.app import main; main()", "detect", str(p),
                        "-o", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "wall.png: no person found" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def _smooth_photo(H: int, W: int) -> np.ndarray:
    """A smooth colour pattern (H, W, 3) uint8 with a dark ellipse 'person' in the middle."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.stack([128 + 90 * np.sin(x / W * 5.0), 128 + 90 * np.cos(y / H * 4.0),
                    128 + 60 * np.sin((x + y) / (W + H) * 7.0)], -1)
    inside = ((x - W / 2) / (0.15 * W)) ** 2 + ((y - H / 2) / (0.4 * H)) ** 2 < 1.0
    img[inside] *= 0.3
    return np.clip(img, 0, 255).astype(np.uint8), inside


def test_a_window_from_a_reduced_copy_is_the_same_crop():
    """warp_window's source_scale: the crop of a window taken from the photo area-averaged to a
    third is the crop of the full photo (same transform, pixels within a level or two)."""
    import cv2

    from phorhum_cli.detect.crop import warp_window

    img, _ = _smooth_photo(1800, 1200)
    window = (-150.0, 100.0, 1500.0)
    full, tf = warp_window(img, window, 256, (255, 255, 255))
    small = cv2.resize(img, (400, 600), interpolation=cv2.INTER_AREA)
    red, tf2 = warp_window(small, window, 256, (255, 255, 255), source_scale=(400 / 1200, 600 / 1800))
    assert tf == tf2
    inner = (slice(8, -8), slice(40, -40))  # away from the padding's edge
    diff = np.abs(full.astype(int) - red.astype(int))[inner]
    assert diff.mean() < 1.0 and np.percentile(diff, 99) <= 4


def test_a_large_photo_is_cut_out_at_the_crops_resolution_with_the_same_result(monkeypatch):
    """crop_from_person on a 3000 x 2000 photo whose person mask is at a reduced resolution (as
    detect_people returns it for a large photo): the same crop and mask, within a level, as
    cutting it out at full resolution from a full-resolution mask."""
    import cv2

    from phorhum_cli.detect import crop as C

    img, inside = _smooth_photo(3000, 2000)
    ys, xs = np.nonzero(inside)
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    full_mask = inside.astype(np.float32)
    small_mask = cv2.resize(full_mask, (1024, 1536), interpolation=cv2.INTER_AREA)
    fast = C.crop_from_person(img, Person(box=box, score=1.0, mask=small_mask), matte=True)
    monkeypatch.setattr(C, "WORK_MIN_SIDE", 10 ** 6)  # everything at the photo's own resolution
    ref = C.crop_from_person(img, Person(box=box, score=1.0, mask=full_mask), matte=True)
    assert fast.transform == ref.transform
    d = np.abs(fast.crop.astype(int) - ref.crop.astype(int))
    assert d.mean() < 1.0
    assert np.abs(fast.mask - ref.mask).mean() < 0.005
    m = fast.mask > 0.5
    assert (m == (ref.mask > 0.5)).mean() > 0.995


def test_a_large_photo_is_detected_on_a_reduced_copy_in_its_own_pixels():
    pytest.importorskip("mediapipe")
    import cv2

    from phorhum_cli.detect import detect_people
    from phorhum_cli.detect.people import DETECT_MAX_SIDE
    from phorhum_cli.io.images import load_image

    img = load_image(_photo("pifu_ryota.png"))
    big = cv2.resize(img, (2560, 2560), interpolation=cv2.INTER_CUBIC)  # 5x: above DETECT_MAX_SIDE
    p, q = detect_people(img)[0], detect_people(big)[0]
    assert q.mask.shape == (DETECT_MAX_SIDE, DETECT_MAX_SIDE)
    assert np.abs(np.asarray(q.box) / 5.0 - np.asarray(p.box)).max() <= 3.0  # pixels of the 512² photo
    seen = (p.landmarks[:, 3] > 0.5) & (q.landmarks[:, 3] > 0.5)
    assert np.abs(q.landmarks[seen, :2] / 5.0 - p.landmarks[seen, :2]).mean() < 2.0
    a, b = crop_person(img), crop_person(big)
    np.testing.assert_allclose(np.asarray(b.transform["window"]) / 5.0, a.transform["window"], rtol=0.01, atol=3.0)
    assert np.abs(a.mask - b.mask).mean() < 0.01


def test_a_full_height_persons_landmarks_are_found_on_the_unmatted_crop():
    """With ``matte`` the crop's background is white, and the unmatted crop beside it is the same
    cut without the whitening; the body fit reads a full-height person's landmarks from that one,
    a partial person's (a portrait) from the matted crop."""
    import dataclasses

    from phorhum_cli.render.mesh_render import render_mesh

    m = _humanoid().apply_translation([0.6, -0.1, 4.5])
    col, mask = render_mesh(m.vertices, m.faces, np.full((len(m.vertices), 3), 0.6), 300, 480)
    img = np.where(mask[..., None], col * 255, 30).astype(np.uint8)
    person = Person(box=tuple(float(v) for v in _box(mask)), score=1.0, mask=mask.astype(np.float32),
                    method="test")
    r = crop_from_person(img, person, size=256, matte=True)
    plain = crop_from_person(img, person, size=256)
    assert plain.unmatted is None and plain.landmark_crop() is plain.crop
    np.testing.assert_array_equal(r.unmatted, plain.crop)
    assert r.crop[0, 0].tolist() == [255, 255, 255] and abs(int(r.unmatted[0, 0, 0]) - 30) <= 2
    inside = r.mask > 0.99
    d = np.abs(r.crop[inside].astype(int) - r.unmatted[inside])  # the person is the same pixels
    assert d.max() <= 2 and d.mean() < 0.01  # (but where the warp mixes in a matte below 1)
    assert not r.partial and r.landmark_crop() is r.unmatted
    assert dataclasses.replace(r, partial=True).landmark_crop() is r.crop
