"""The unseen side's colour before and after a photo-albedo rule (README "Photo albedo").

Run: .venv/bin/python examples/make_body_match_picture.py OUT.png [--before FIELD=VALUE ...] RESULT_DIR...
For each ``phorhum reconstruct`` folder a row: the input crop, the albedo from the front and the
back with the ``PhotoAlbedoConfig`` fields set as ``--before`` says (default
``body_match=False``: the colour gains matched over the nearest seen surface in 3D), then the
same two with the defaults. Pictures in the README:
``examples/pictures/photo_albedo/body_match.png`` (pifu_ryota, default ``--before``) and
``examples/pictures/photo_albedo/same_garment.png`` (matplotlib_grace_hopper,
``--before match_same_garment=0``).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from make_greyscale_picture import row  # noqa: E402


def main() -> None:
    from PIL import Image

    from phorhum_cli.texture.photo_albedo import PhotoAlbedoConfig

    args = sys.argv[1:]
    out, before, dirs = Path(args.pop(0)), {}, []
    while args:
        a = args.pop(0)
        if a == "--before":
            k, v = args.pop(0).split("=", 1)
            default = getattr(PhotoAlbedoConfig, k)
            before[k] = (v.lower() in ("1", "true")) if isinstance(default, bool) else type(default)(v)
        else:
            dirs.append(Path(a))
    cfgs = (PhotoAlbedoConfig(**(before or {"body_match": False})), PhotoAlbedoConfig())
    Image.fromarray(np.concatenate([row(d, configs=cfgs) for d in dirs], 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
