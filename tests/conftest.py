"""Shared fixtures: a tiny checkpoint and a generated person-like image."""
from __future__ import annotations

import os

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import pytest
import torch


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """A freshly initialised `tiny` model saved as a phorhum checkpoint (for plumbing tests)."""
    from phorhum_cli.config import ModelConfig
    from phorhum_cli.io.checkpoints import save_model
    from phorhum_cli.model.phorhum import build_model

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.safetensors"
    save_model(build_model(ModelConfig.tiny()), path)
    return path


@pytest.fixture(scope="session")
def person_image(tmp_path_factory):
    """A 96x96 PNG of a stick person on a grey background."""
    from PIL import Image, ImageDraw

    im = Image.new("RGB", (96, 96), (120, 130, 140))
    d = ImageDraw.Draw(im)
    d.ellipse((40, 8, 56, 24), fill=(220, 180, 150))
    d.rectangle((38, 24, 58, 60), fill=(200, 40, 40))
    d.rectangle((40, 60, 47, 90), fill=(30, 30, 120))
    d.rectangle((49, 60, 56, 90), fill=(30, 30, 120))
    path = tmp_path_factory.mktemp("img") / "person.png"
    im.save(path)
    return path
