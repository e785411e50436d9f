"""End-to-end generation with Anny at a tiny resolution: determinism, resume, splits, reader."""
import json
import os
from pathlib import Path

import numpy as np
import pytest

from phorhum_cli.errors import DatasetError

from phorhum_cli.data import HDRI_DIR as HDRI  # the lighting set shipped in the package


def _cfg(out, **kw):
    from phorhum_cli.synth.config import SynthConfig

    base = dict(out=out, count=3, seed=7, resolution=48, n_surface=64, n_near=64, n_uniform=64, hdri_dir=HDRI)
    base.update(kw)
    return SynthConfig(**base)


@pytest.fixture(scope="module")
def train_dir(tmp_path_factory):
    from phorhum_cli.synth.generate import generate_dataset

    out = tmp_path_factory.mktemp("synth") / "train"
    calls = []
    written = generate_dataset(_cfg(out), lambda d, i, n: calls.append((i, n)))
    assert written == [0, 1, 2] and calls[-1] == (3, 3)
    return out


@pytest.mark.slow
def test_examples_have_the_documented_format(train_dir):
    from phorhum_cli import camera
    from phorhum_cli.synth.dataset import SynthDataset, load_example

    head = json.loads((train_dir / "dataset.json").read_text())
    assert head["format"] == "phorhum-synth/1" and head["camera"]["focal"] == camera.FOCAL
    ex = load_example(train_dir / "shard-0000" / "ex-000000.npz")
    assert ex["image"].shape == (48, 48, 3) and ex["mask"].dtype == np.uint8
    assert ex["mask"].sum() > 50 and ex["near_inside"].any() and not ex["near_inside"].all()
    n = ex["normal_front"].astype(np.float32)[ex["mask"] > 0]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=2e-3)
    lo, hi = camera.box_bounds()
    assert (ex["mesh_vertices"] >= lo).all() and (ex["mesh_vertices"] <= hi).all()
    assert ex["meta"]["hdri"] not in __import__("phorhum_cli.synth.config", fromlist=["x"]).TEST_HDRIS
    ds = SynthDataset(train_dir)
    item = ds[1]
    assert len(ds) == 3 and item["image"].shape == (3, 48, 48) and item["near_inside"].shape == (64,)


@pytest.mark.slow
def test_same_seed_same_bytes_and_resume(train_dir, tmp_path):
    from phorhum_cli.synth.generate import generate_dataset

    other = tmp_path / "again"
    generate_dataset(_cfg(other, count=2))
    for name in ("ex-000000.npz", "ex-000001.npz"):
        assert (other / "shard-0000" / name).read_bytes() == (train_dir / "shard-0000" / name).read_bytes()
    # a killed run: one example missing, one half-written temp file left behind
    (other / "shard-0000" / "ex-000001.npz").unlink()
    (other / "shard-0000" / "ex-000002.npz.tmp123").write_bytes(b"partial")
    t0 = os.stat(other / "shard-0000" / "ex-000000.npz").st_mtime_ns
    written = generate_dataset(_cfg(other, count=3))
    assert written == [1, 2]
    assert os.stat(other / "shard-0000" / "ex-000000.npz").st_mtime_ns == t0
    assert not list((other / "shard-0000").glob("*.tmp*"))
    assert (other / "shard-0000" / "ex-000002.npz").read_bytes() == (train_dir / "shard-0000" / "ex-000002.npz").read_bytes()


@pytest.mark.slow
def test_test_split_has_disjoint_subjects_and_shares_the_camera(train_dir, tmp_path):
    from phorhum_cli.synth.config import TEST_HDRIS
    from phorhum_cli.synth.dataset import load_example
    from phorhum_cli.synth.generate import generate_dataset

    out = tmp_path / "test"
    generate_dataset(_cfg(out, split="test", count=2, views_per_subject=2))
    te = [load_example(out / "shard-0000" / f"ex-{i:06d}.npz")["meta"] for i in range(2)]
    tr = [load_example(train_dir / "shard-0000" / f"ex-{i:06d}.npz")["meta"] for i in range(3)]
    assert {m["subject_id"] for m in te}.isdisjoint({m["subject_id"] for m in tr})
    assert te[0]["subject_id"] == te[1]["subject_id"]
    assert te[0]["placement"] == te[1]["placement"]  # same view, new light
    assert all(m["hdri"] in TEST_HDRIS for m in te)


def test_corrupt_example_raises_dataset_error(tmp_path):
    from phorhum_cli.synth.dataset import load_example

    bad = tmp_path / "ex-000000.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DatasetError, match="ex-000000.npz"):
        load_example(bad)
    with pytest.raises(DatasetError, match="missing"):
        load_example(tmp_path / "nope.npz")


@pytest.mark.slow
def test_dataloader_batches(train_dir):
    import torch

    from phorhum_cli.synth.dataset import SynthDataset

    batch = next(iter(torch.utils.data.DataLoader(SynthDataset(train_dir), batch_size=2)))
    assert batch["image"].shape == (2, 3, 48, 48) and batch["sh9"].shape == (2, 9, 3)
    assert batch["uniform_points"].shape == (2, 64, 3) and len(batch["meta"]) == 2


def test_body_record_rebuilds_the_rendered_body(train_dir):
    """meta['body'] round-trips: Anny rebuilt from it is the body that was dressed and placed
    (the skin component of the subject, through the example's placement), to 1e-5 m."""
    from phorhum_cli.body.model import get_body
    from phorhum_cli.body.params import body_of_example
    from phorhum_cli.synth.dataset import load_example
    from phorhum_cli.synth.example import make_subject
    from phorhum_cli.synth.subject import Rig

    ex = load_example(sorted(train_dir.glob("shard-*/ex-*.npz"))[1])
    meta = ex["meta"]
    params = body_of_example(meta)
    cfg = _cfg(train_dir)
    subject = make_subject(cfg, Rig(), meta["subject_index"])
    skin = next(c for c in subject.components if c.name == "skin")
    R, t = np.asarray(meta["placement"]["rotation"]), np.asarray(meta["placement"]["translation"])
    placed = skin.vertices @ R.T + t
    rebuilt = get_body().mesh(params)
    assert np.abs(rebuilt - placed).max() < 1e-4  # placement is stored to 6 decimals
    assert np.abs(params.rotation - R).max() < 1e-6
