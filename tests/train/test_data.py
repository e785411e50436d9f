"""Input augmentation of the training data: real-photo degradations on the input only."""
from __future__ import annotations

import numpy as np
import torch

from phorhum_cli.train.config import TrainConfig
from phorhum_cli.train.data import SynthTrainDataset, augment_input


def _disc(R: int = 128):
    yy, xx = np.mgrid[:R, :R]
    mask = (yy - R / 2) ** 2 + (xx - R / 2) ** 2 < (R / 4) ** 2
    img = np.full((R, R, 3), 255, np.uint8)
    img[mask] = (40, 90, 160)
    return img, mask


def test_augment_keeps_the_matte_and_stays_close_inside():
    img, mask = _disc()
    dist_out = np.hypot(*np.mgrid[:128, :128] - 64.0) - 32.0  # signed distance to the disc edge (px)
    changed = 0
    for seed in range(20):
        out = augment_input(img, mask, np.random.default_rng(seed), matte=True)
        assert out.shape == img.shape and out.dtype == np.uint8
        assert (out[dist_out > 6] == 255).all()  # far outside: still white background
        inner = dist_out < -6
        diff = np.abs(out[inner].astype(int) - img[inner].astype(int))
        assert diff.mean() < 20, (seed, diff.mean())  # degraded, not replaced
        changed += diff.mean() > 0.5
        again = augment_input(img, mask, np.random.default_rng(seed), matte=True)
        assert np.array_equal(out, again)  # a function of the seed
    assert changed >= 10  # most draws do change the input


def test_dataset_augments_the_input_only(sphere_data):
    cfg = TrainConfig.tiny()
    plain = SynthTrainDataset(sphere_data, cfg, 32, matte=True)[(3, 1)]
    aug_cfg = cfg.replace(augment=1.0)
    aug = SynthTrainDataset(sphere_data, aug_cfg, 32, matte=True)
    a = aug[(3, 1)]
    assert (a["image"] - plain["image"]).abs().mean() > 1e-3
    b = aug[(3, 1)]
    assert torch.equal(a["image"], b["image"])
    # the supervision is drawn apart from the augmentation: identical targets
    for k in ("patch_rgb", "patch_uv", "surface_points", "surface_albedo", "near_inside", "shade_rgb"):
        assert torch.equal(a[k], plain[k]), k
