"""Bodies fitted to a dataset's own pictures (`phorhum fit-dataset`) and training around them."""
from __future__ import annotations

import json
import shutil
import sys

import numpy as np
import pytest
import torch

from phorhum_cli.body.dataset_fits import (FIT_FORMAT, _write_matte, fit_dataset, fit_path, matte_path, read_fit,
                                           read_matte)
from phorhum_cli.body.model import ANNY_TO_CAMERA, PHENOTYPES, get_body
from phorhum_cli.body.params import BodyParams
from phorhum_cli.errors import DatasetError
from phorhum_cli.train.config import TrainConfig
from phorhum_cli.train.data import SynthTrainDataset


def _params(z: float, bend: float = 0.0) -> BodyParams:
    return BodyParams({k: 0.5 for k in PHENOTYPES}, {"lowerarm01.L": [-bend, 0.0, 0.0]}, ANNY_TO_CAMERA.copy(),
                      np.array([0.0, 0.1, z]))


def _write_fit(example, params: BodyParams, converged: bool = True) -> None:
    fit_path(example).write_text(json.dumps({"format": FIT_FORMAT, "example": example.name,
                                             "params": params.to_json(), "converged": converged}))


@pytest.fixture(scope="module")
def sphere_data(tmp_path_factory):
    """4 sphere examples at 64 px (as tests/train's fixture)."""
    from phorhum_cli.train.toy import write_sphere_dataset

    folder = tmp_path_factory.mktemp("spheres")
    write_sphere_dataset(folder, 4, resolution=64, seed=1, n_samples=1024)
    return folder


@pytest.fixture()
def body_data(sphere_data, tmp_path):
    """The sphere dataset with a true body record in every example's meta."""
    d = tmp_path / "data"
    shutil.copytree(sphere_data, d)
    files = sorted(d.glob("shard-*/ex-*.npz"))
    for f in files:
        with np.load(f) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays["meta"]))
        meta["body"] = _params(2.8).to_json()
        arrays["meta"] = np.array(json.dumps(meta))
        np.savez(f, **arrays)
    return d, files


def test_fit_record_round_trip_and_rejects(tmp_path):
    ex = tmp_path / "ex-000007.npz"
    assert fit_path(ex).name == "ex-000007.fit.json" and read_fit(ex) is None  # none stored
    p = _params(3.1, 0.4)
    _write_fit(ex, p)
    got = read_fit(ex)
    assert got.bone_rotvecs == p.bone_rotvecs and np.allclose(got.translation, p.translation)
    _write_fit(ex, p, converged=False)
    assert read_fit(ex) is None  # a fit that did not converge is not trained on
    fit_path(ex).write_text(json.dumps({"format": FIT_FORMAT, "failed": "no landmarks"}))
    assert read_fit(ex) is None
    fit_path(ex).write_text("{not json")
    with pytest.raises(DatasetError, match="ex-000007.fit.json"):
        read_fit(ex)


def test_training_draws_the_fitted_body_for_its_share(body_data):
    """share 1: the stored fit replaces the perturbed true body, and nothing else of the draw
    changes; an example without a fit keeps the perturbed true body; share 0 ignores fits."""
    d, files = body_data
    fitted = _params(3.3, 0.5)
    _write_fit(files[0], fitted)
    cfg = TrainConfig.tiny()
    plain = SynthTrainDataset(d, cfg, 32, matte=True, bodies=True)
    share = SynthTrainDataset(d, cfg.replace(fitted_body_share=1.0), 32, matte=True, bodies=True)
    a, b = plain[(3, 0)], share[(3, 0)]
    assert json.loads(b["body"])["translation"] == pytest.approx([0.0, 0.1, 3.3])
    assert json.loads(b["body"])["bone_rotvecs"] == fitted.to_json()["bone_rotvecs"]
    assert json.loads(a["body"])["translation"][2] != pytest.approx(3.3, abs=0.05)  # perturbed true body
    for k in ("image", "surface_points", "near_points", "uniform_points"):
        assert torch.equal(a[k], b[k]), k
    c = json.loads(share[(3, 1)]["body"])  # no fit stored for example 1
    assert abs(c["translation"][2] - 2.8) < 0.3 and c["translation"][2] != 3.3
    fit_path(files[1]).write_text("garbage")  # a broken sidecar costs its fit, not the example
    assert abs(json.loads(share[(3, 1)]["body"])["translation"][2] - 2.8) < 0.3


def test_fit_dataset_records_pictures_without_a_person(sphere_data, tmp_path, monkeypatch, capsys):
    """The sphere pictures show nobody: each gets a 'failed' record (so a rerun skips it), and
    the command reports the counts; a folder that is no dataset is refused with exit 2."""
    d = tmp_path / "data"
    shutil.copytree(sphere_data, d)
    counts = fit_dataset(get_body("cpu"), d, stride=2)
    assert counts["examples"] == 2 and counts["failed"] == 2 and counts["fitted"] == 0
    recs = [json.loads(fit_path(f).read_text()) for f in sorted(d.glob("shard-*/ex-*.npz"))[::2]]
    assert all(r["format"] == FIT_FORMAT and "landmarks" in r["failed"] for r in recs)
    from phorhum_cli.cli.app import main

    def run(*args):
        monkeypatch.setattr(sys, "argv", ["phorhum", "fit-dataset", *map(str, args)])
        try:
            main()
        except SystemExit as exc:
            return exc.code
        return 0

    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert run(d, "--stride", "2", "--threads", "1") == 0  # --threads reaches torch (one core per job)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
    assert "2 already fitted" in " ".join(capsys.readouterr().err.split())  # rich wraps its lines
    assert run(tmp_path) == 2
    assert "no dataset.json" in capsys.readouterr().err


def test_unwritable_dataset_is_a_one_line_error(sphere_data, tmp_path, monkeypatch):
    """A folder the fits cannot be written into: OutputError naming the file, no partial file."""
    from phorhum_cli.body import dataset_fits
    from phorhum_cli.errors import OutputError

    d = tmp_path / "data"
    shutil.copytree(sphere_data, d)

    def refuse(**kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("phorhum_cli.io.atomic.mkstemp", refuse)
    with pytest.raises(OutputError, match="make the dataset folder writable"):
        dataset_fits._write_json(d / "shard-0000" / "ex-000000.fit.json", {"format": FIT_FORMAT})
    assert not list(d.glob("shard-*/*.fit.json"))


def test_training_mattes_its_share_of_inputs_with_the_stored_detector_matte(body_data):
    """share 1: an example with a stored matte is matted with it (a matte that cuts the lower
    half off leaves that half white), nothing else of the draw changes; an example without one,
    and share 0, keep the exact mask; a broken matte file costs the matte, not the example."""
    d, files = body_data
    cfg = TrainConfig.tiny()
    with np.load(files[0]) as z:
        R, mask = z["image"].shape[0], z["mask"].astype(bool)
    cut = mask.astype(np.float32)
    cut[R // 2:] = 0.0  # the detector missed the lower half
    _write_matte(matte_path(files[0]), cut)
    assert np.array_equal(read_matte(files[0], R), cut)
    plain = SynthTrainDataset(d, cfg, R, matte=True, bodies=True)
    share = SynthTrainDataset(d, cfg.replace(detector_matte_share=1.0), R, matte=True, bodies=True)
    a, b = plain[(3, 0)], share[(3, 0)]
    lower = torch.from_numpy(mask[R // 2:])
    assert (a["image"][:, R // 2:][:, lower] < 0.99).any()  # the exact mask keeps the lower half
    assert torch.all(b["image"][:, R // 2:][:, lower] == 1.0)  # white where the detector saw nobody
    assert torch.equal(a["image"][:, :R // 2], b["image"][:, :R // 2])
    for k in ("surface_points", "near_points", "uniform_points", "body"):
        assert (a[k] == b[k]) if isinstance(a[k], str) else torch.equal(a[k], b[k]), k
    assert torch.equal(plain[(3, 1)]["image"], share[(3, 1)]["image"])  # no matte stored for example 1
    matte_path(files[0]).write_bytes(b"not a png")
    with pytest.raises(DatasetError, match="ex-000000.matte.png"):
        read_matte(files[0], R)
    assert torch.equal(share[(3, 0)]["image"], a["image"])


def test_fit_dataset_writes_no_matte_where_nobody_is_found(sphere_data, tmp_path):
    """--mattes on pictures without a person: no matte file, counted as such."""
    d = tmp_path / "data"
    shutil.copytree(sphere_data, d)
    counts = fit_dataset(get_body("cpu"), d, stride=2, mattes=True)
    assert counts["mattes"] == 0 and counts["no_matte"] == 2
    assert not list(d.glob("shard-*/*.matte.png"))
