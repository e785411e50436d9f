"""Data shipped with the package: the CC0 lighting set and the scene photos that ``phorhum synth``
renders people under and in front of (licences in ``LICENSES.md`` beside this file)."""
from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent
HDRI_DIR = DATA_DIR / "hdri"
"""14 equirectangular environment maps, 1024x512 (.exr/.hdr), CC0."""
SCENES_DIR = DATA_DIR / "scenes"
"""3 background photos without people (public domain / Apache-2.0 / BSD-3)."""
