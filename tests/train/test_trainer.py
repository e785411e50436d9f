"""The real training loop on the tiny preset: it learns, resumes bit for bit, skips bad data."""
from __future__ import annotations

import csv
import logging
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import ConfigError, OutputError
from phorhum_cli.io.checkpoints import load_model
from phorhum_cli.model.phorhum import build_model
from phorhum_cli.train.config import TrainConfig
from phorhum_cli.train.data import StepBatchSampler, SynthTrainDataset, collate
from phorhum_cli.train.trainer import train


def _probe(model, data, cfg) -> dict[str, float]:
    """Sign accuracy on near / uniform samples, mean |d| on the surface, albedo L1."""
    ds = SynthTrainDataset(data, cfg.replace(n_surface=512, n_near=512, n_uniform=512), 32)
    batch = collate([ds[(10_000, i)] for i in range(len(ds))])
    with torch.no_grad():
        enc = model.encode(batch["image"])
        sd_s, alb_s = model.query(enc, batch["surface_points"])
        sd_n, _ = model.query(enc, batch["near_points"])
        sd_u, _ = model.query(enc, batch["uniform_points"])
    return {"acc_near": ((sd_n < 0).float() == batch["near_inside"]).float().mean().item(),
            "acc_uniform": ((sd_u < 0).float() == batch["uniform_inside"]).float().mean().item(),
            "surf": sd_s.abs().mean().item(),
            "albedo": (alb_s - batch["surface_albedo"]).abs().mean().item()}


def test_tiny_overfits_a_few_spheres(sphere_data, tmp_path):
    cfg = TrainConfig.tiny().replace(steps=150, checkpoint_every=150, val_every=150)
    torch.manual_seed(cfg.seed)
    before = _probe(build_model(ModelConfig.tiny()), sphere_data, cfg)
    rows = []
    train(sphere_data, tmp_path / "run", ModelConfig.tiny(), cfg, progress=lambda d, t, r: rows.append(r))
    after = _probe(load_model(tmp_path / "run" / "last.safetensors"), sphere_data, cfg)

    first = np.mean([r["total"] for r in rows[:10]])
    last = np.mean([r["total"] for r in rows[-10:]])
    assert last < first / 4, (first, last)
    # near-surface signs are the hard ones (the sphere prior gets most uniform samples right)
    assert after["acc_near"] > 0.7 and after["acc_near"] > before["acc_near"] + 0.12, (before, after)
    assert after["acc_uniform"] > 0.97
    assert after["surf"] < before["surf"] / 3, (before, after)
    assert after["albedo"] < before["albedo"] - 0.02, (before, after)
    # shading learnt: L_s (weight 50) falls by an order of magnitude
    assert np.mean([r["s"] for r in rows[-10:]]) < np.mean([r["s"] for r in rows[:10]]) / 10

    run = tmp_path / "run"
    for name in ("last.safetensors", "state.safetensors", "config.json", "log.csv", "val/step-0000150.png"):
        assert (run / name).is_file(), name
    with open(run / "log.csv") as fh:
        log = list(csv.DictReader(fh))
    assert len(log) == 150 and {"g", "l", "e", "a", "r", "vgg", "c", "s", "lr", "k", "sec_per_step"} <= set(log[0])
    from PIL import Image

    assert Image.open(run / "val" / "step-0000150.png").size == (5 * 32, 2 * 32)


def test_resume_is_bit_for_bit(sphere_data, tmp_path):
    cfg = TrainConfig.tiny().replace(steps=6, checkpoint_every=3)
    train(sphere_data, tmp_path / "straight", ModelConfig.tiny(), cfg)
    # "killed" after step 3: a run that stops there, then a resumed one to step 6
    train(sphere_data, tmp_path / "split", ModelConfig.tiny(), cfg.replace(steps=3))
    with pytest.raises(OutputError, match="--resume"):
        train(sphere_data, tmp_path / "split", ModelConfig.tiny(), cfg)
    train(sphere_data, tmp_path / "split", ModelConfig.tiny(), cfg, resume=True)

    a = load_file(str(tmp_path / "straight" / "state.safetensors"))
    b = load_file(str(tmp_path / "split" / "state.safetensors"))
    assert a.keys() == b.keys() and any(k.startswith("adam.") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    wa = load_file(str(tmp_path / "straight" / "last.safetensors"))
    wb = load_file(str(tmp_path / "split" / "last.safetensors"))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    with open(tmp_path / "split" / "log.csv") as fh:
        assert [int(r["step"]) for r in csv.DictReader(fh)] == [1, 2, 3, 4, 5, 6]


def test_sampler_is_a_function_of_the_step():
    s = StepBatchSampler(10, 2, 0, 12, seed=3, rank=0, world=2)
    full = list(s)
    resumed = list(StepBatchSampler(10, 2, 5, 12, seed=3, rank=0, world=2))
    assert full[5:] == resumed
    other = list(StepBatchSampler(10, 2, 0, 12, seed=3, rank=1, world=2))
    # within an epoch (2 steps of 4) the ranks see disjoint examples, each once
    epoch = [i for st in full[:2] for _, i in st] + [i for st in other[:2] for _, i in st]
    assert len(set(epoch)) == 8


def test_corrupt_examples_are_skipped(sphere_data, tmp_path, caplog):
    data = tmp_path / "data"
    shutil.copytree(sphere_data, data)
    paths = sorted(data.glob("shard-*/ex-*.npz"))
    paths[1].write_bytes(paths[1].read_bytes()[:200])  # truncated npz
    with np.load(paths[2]) as z:  # a missing key
        arrays = {k: z[k] for k in z.files if k != "surface_normals"}
    np.savez(paths[2], **arrays)
    cfg = TrainConfig.tiny().replace(steps=2, batch_size=4, checkpoint_every=2)
    with caplog.at_level(logging.WARNING, logger="phorhum_cli.train.data"):
        last = train(data, tmp_path / "run", ModelConfig.tiny(), cfg).last
    assert np.isfinite(last["total"]) and last["step"] == 2
    msgs = [r.getMessage() for r in caplog.records if "skipping corrupt example" in r.getMessage()]
    assert any(str(paths[1]) in m for m in msgs) and any("surface_normals" in m for m in msgs)
    with open(tmp_path / "run" / "log.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert int(rows[0]["skipped"]) >= 2



def test_train_only_freezes_everything_else(sphere_data, tmp_path):
    """--set train_only=shading,illum: the shading network and light encoder learn (L_s falls)
    while every other weight (the geometry included) stays exactly as initialised."""
    cfg = TrainConfig.tiny().replace(steps=40, checkpoint_every=40, train_only="shading,illum")
    torch.manual_seed(cfg.seed)
    start = build_model(ModelConfig.tiny())
    rows = []
    train(sphere_data, tmp_path / "run", ModelConfig.tiny(), cfg, progress=lambda d, t, r: rows.append(r))
    trained = load_model(tmp_path / "run" / "last.safetensors")
    s0, s1 = start.state_dict(), trained.state_dict()
    changed = [k for k in s0 if not torch.equal(s0[k], s1[k])]
    assert changed and all(k.startswith(("shading.", "illum.")) for k in changed), changed
    assert np.mean([r["s"] for r in rows[-5:]]) < np.mean([r["s"] for r in rows[:5]]) / 3
    with pytest.raises(ConfigError, match="matches no parameter"):
        train(sphere_data, tmp_path / "none", ModelConfig.tiny(), cfg.replace(train_only="nothing.here"))


def test_init_may_change_the_bounds_and_names_what_else_differs(sphere_data, tmp_path):
    """--init with another growth bound (the arms' one included) continues the weights; another
    architecture is refused with the fields that differ named."""
    import dataclasses

    cfg = TrainConfig.tiny().replace(steps=2, checkpoint_every=2)
    train(sphere_data, tmp_path / "a", ModelConfig.tiny(), cfg)
    init = tmp_path / "a" / "last.safetensors"
    bounded = dataclasses.replace(ModelConfig.tiny(), body_residual_arms=0.1)
    train(sphere_data, tmp_path / "b", bounded, cfg, init=init)
    assert load_model(tmp_path / "b" / "last.safetensors").cfg.body_residual_arms == 0.1
    wider = dataclasses.replace(ModelConfig.tiny(), mlp_width=ModelConfig.tiny().mlp_width * 2)
    with pytest.raises(ConfigError, match="differs in mlp_width"):
        train(sphere_data, tmp_path / "c", wider, cfg, init=init)


@pytest.mark.parametrize("render_geometry", [True, False])
def test_render_geometry_switch_decides_whether_the_colour_terms_move_the_surface(sphere_data, render_geometry):
    """The traced patches' colour terms (L_r, L_VGG, L_c) reach the field's SDF output only
    through the differentiable hits and their normals: with ``render_geometry=False`` its row of
    the last layer gets no gradient from them, while the albedo rows still do."""
    from phorhum_cli.train.objective import PhorhumObjective

    cfg = TrainConfig.tiny().replace(render_geometry=render_geometry, w_ray_sign=0.0)
    torch.manual_seed(0)
    model = build_model(ModelConfig.tiny())
    ds = SynthTrainDataset(sphere_data, cfg, 32)
    batch = collate([ds[(7, i)] for i in range(2)])
    obj = PhorhumObjective(model, cfg)
    enc = model.encode(batch["image"])
    terms: dict = {}
    loss = obj._rendering(enc, batch, terms, model.sharpness)
    assert terms["hit_front"] > 0.5  # the tiny sphere prior is hit: there is something to learn from
    model.zero_grad()
    loss.backward()
    w = model.field.out.weight.grad  # (4, width): row 0 the SDF, rows 1-3 the albedo
    assert w[1:].abs().sum() > 0
    sdf_grad = w[0].abs().sum().item() + model.field.out.bias.grad[0].abs().item()
    if render_geometry:
        assert sdf_grad > 1e-6
    else:
        assert sdf_grad == 0.0
