"""Group pictures: subjects where their alpha says, the scene elsewhere; every bad input."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "texture"))
from result_fixture import make_result_dir  # noqa: E402

from phorhum_cli.errors import ConfigError, InputImageError, LightError, MeshError  # noqa: E402


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    root = tmp_path_factory.mktemp("subjects")
    a = make_result_dir(root)
    b = root / "second"
    shutil.copytree(a, b)
    scene = root / "scene.png"
    from phorhum_cli.io.images import save_png

    yy, xx = np.mgrid[0:120, 0:180]
    save_png(scene, np.stack([xx / 180, yy / 120, 0.5 + 0 * xx], -1).astype(np.float32))
    return root, a, b, scene


def _png(p):
    from PIL import Image

    return np.asarray(Image.open(p)).astype(np.int32)


@pytest.mark.parametrize("backend", ["raycast", "gl"])
def test_subject_pixels_where_alpha_scene_elsewhere(two, tmp_path, backend):
    from phorhum_cli.composite import make_group_picture

    root, a, b, scene = two
    paths = make_group_picture(scene, [a, b], tmp_path / "group.png", device="cpu", backend=backend)
    img, sc = _png(paths["image"]), _png(scene)
    l0, l1, sh = _png(paths["layer0"]), _png(paths["layer1"]), _png(paths["shadow"])
    assert img.shape == sc.shape == (120, 180, 3)
    a0, a1 = l0[..., 3] == 255, l1[..., 3] == 255
    assert a0.sum() > 200 and a1.sum() > 200 and not (a0 & a1).any()
    # Left subject on the left, right on the right.
    assert np.nonzero(a0)[1].mean() < 90 < np.nonzero(a1)[1].mean()
    assert np.abs(img[a0] - l0[a0][:, :3]).max() <= 1
    assert np.abs(img[a1] - l1[a1][:, :3]).max() <= 1
    free = ~(a0 | a1) & (sh[..., 3] == 0)
    assert free.mean() > 0.3
    assert np.abs(img[free] - sc[free]).max() <= 1
    # Contact shadows darken the ground under the subjects, nowhere above their feet.
    shade = (sh[..., 3] > 10) & ~(a0 | a1)
    assert shade.any() and (img[shade].sum(1) <= sc[shade].sum(1) + 3).all()
    for k in ("scene", "record"):
        assert paths[k].exists()
    from phorhum_cli.io.checkpoints import load_model
    from phorhum_cli.light.code import exposure_gain

    rec = json.loads(paths["record"].read_text())  # the subjects' own network, the scene's code
    model = load_model(json.loads((a / "result.json").read_text())["checkpoint"])
    gain = exposure_gain(model, np.asarray(rec["code"], np.float32))
    assert rec["exposure"]["mode"] == "auto" and abs(rec["exposure"]["gain"] - gain) < 1e-6
    import trimesh
    glb = trimesh.load(paths["scene"])
    assert len(glb.geometry) == 3  # two subjects and the ground


def test_people_in_a_black_and_white_scene_are_black_and_white(two, tmp_path):
    """A greyscale scene: the subjects come out in greys (the luminance of their relit colours),
    the record says so; in the colour scene the same subjects keep their colour."""
    from phorhum_cli.composite import make_group_picture
    from phorhum_cli.io.images import save_png

    root, a, b, scene = two
    grey = tmp_path / "grey.png"
    save_png(grey, np.repeat(_png(scene)[..., :1], 3, axis=-1).astype(np.uint8))
    colour = make_group_picture(scene, [a], tmp_path / "colour.png", device="cpu", backend="raycast")
    bw = make_group_picture(grey, [a], tmp_path / "bw.png", device="cpu", backend="raycast")
    lc, lg = _png(colour["layer0"]), _png(bw["layer0"])
    on_c, on_g = lc[..., 3] == 255, lg[..., 3] == 255
    assert np.array_equal(on_c, on_g) and on_g.sum() > 200
    spread = lambda px: px[:, :3].max(1) - px[:, :3].min(1)  # noqa: E731
    assert spread(lc[on_c]).mean() > 3  # the subject's own (faint) colours
    assert spread(lg[on_g]).max() <= 1 and spread(_png(bw["image"])[on_g]).max() <= 1
    y = lc[on_c][:, :3] @ np.array([0.2126, 0.7152, 0.0722])
    assert np.abs(lg[on_g][:, 0] - y).max() <= 2  # the same light, its luminance
    assert json.loads(bw["record"].read_text())["greyscale_scene"] is True
    assert json.loads(colour["record"].read_text())["greyscale_scene"] is False


def test_layout_file_moves_and_scales(two, tmp_path):
    from phorhum_cli.composite import make_group_picture

    root, a, b, scene = two
    lay = tmp_path / "layout.json"
    lay.write_text(json.dumps({"subjects": [{"name": "subject", "x": -0.5, "z": 4.0, "yaw": 30},
                                            {"name": "second", "x": 0.6, "z": 6.0, "scale": 0.8}]}))
    paths = make_group_picture(scene, [a, b], tmp_path / "g.png", layout=lay, device="cpu", backend="raycast")
    rec = json.loads(paths["record"].read_text())
    assert rec["subjects"]["second"]["z"] == 6.0 and rec["subjects"]["subject"]["yaw"] == 30
    # Farther and smaller: fewer pixels.
    assert (_png(paths["layer1"])[..., 3] > 0).sum() < (_png(paths["layer0"])[..., 3] > 0).sum()


def _no_output(d: Path, stem: str = "bad"):
    left = [p.name for p in d.iterdir() if p.name.startswith(stem) or p.name.startswith(f".{stem}")]
    assert not left, left


def test_bad_inputs_raise_typed_errors_and_write_nothing(two, tmp_path):
    from phorhum_cli.composite import make_group_picture
    from phorhum_cli.io.images import save_png

    root, a, b, scene = two
    out = tmp_path / "bad.png"
    tiny = tmp_path / "tiny_scene.png"
    save_png(tiny, np.zeros((40, 40, 3), np.uint8))
    with pytest.raises(InputImageError, match="40x40"):
        make_group_picture(tiny, [a], out, device="cpu")
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    with pytest.raises(InputImageError):
        make_group_picture(broken, [a], out, device="cpu")
    empty = tmp_path / "empty_subject"
    empty.mkdir()
    with pytest.raises(MeshError, match="empty_subject"):
        make_group_picture(scene, [a, empty], out, device="cpu")
    lf = tmp_path / "light.json"
    lf.write_text(json.dumps({"format": "phorhum-light/1", "code": [0.1] * 5}))
    with pytest.raises(LightError, match="5 values"):
        make_group_picture(scene, [a], out, light=lf, device="cpu")
    with pytest.raises(LightError, match="positive"):
        make_group_picture(scene, [a], out, device="cpu", exposure=0.0)
    lay = tmp_path / "lay.json"
    lay.write_text("{subjects: oops")
    with pytest.raises(ConfigError, match="not valid JSON"):
        make_group_picture(scene, [a], out, layout=lay, device="cpu")
    lay.write_text(json.dumps({"subjects": {"nobody": {"x": 1}}}))
    with pytest.raises(ConfigError, match="unknown subject 'nobody'"):
        make_group_picture(scene, [a], out, layout=lay, device="cpu")
    lay.write_text(json.dumps({"subjects": {"subject": {"x": "left"}}}))
    with pytest.raises(ConfigError, match="finite number"):
        make_group_picture(scene, [a], out, layout=lay, device="cpu")
    _no_output(tmp_path)


def test_cli_exit_code_2_and_one_line(two, tmp_path):
    root, a, b, scene = two
    lay = tmp_path / "lay.json"
    lay.write_text(json.dumps({"subjects": {"ghost": {}}}))
    r = subprocess.run([sys.executable, "-c", "from phorhum_cli.cli.app import main; main()", "composite", str(scene), str(a),
                        "-o", str(tmp_path / "bad.png"), "--layout", str(lay), "--device", "cpu"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "ghost" in err[0] and "Traceback" not in r.stderr
    _no_output(tmp_path)


def test_all_commands_in_help():
    from typer.testing import CliRunner

    from phorhum_cli.cli.app import app

    out = CliRunner().invoke(app, ["--help"]).output
    for cmd in ("detect", "bake", "light", "relight", "composite"):
        assert cmd in out, cmd


def test_photo_subject_is_reconstructed_on_the_fly(two, tmp_path, tiny_checkpoint):
    from phorhum_cli.composite import make_group_picture

    root, a, b, scene = two
    photo = Path(__file__).resolve().parents[2] / "examples" / "pifu_ryota.png"
    if not photo.exists():
        pytest.skip("examples/pifu_ryota.png missing")
    paths = make_group_picture(scene, [photo, a], tmp_path / "mixed.png", checkpoint=tiny_checkpoint,
                               resolution=32, device="cpu", backend="raycast")
    rec = json.loads(paths["record"].read_text())
    assert list(rec["subjects"]) == ["pifu_ryota", "subject"]
    assert (_png(paths["layer0"])[..., 3] > 0).sum() > 50
