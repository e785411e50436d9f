"""The unseen side's colour matched in 3D and on the fitted body (``PhotoAlbedoConfig.body_match``,
README "Photo albedo").

Run: .venv/bin/python examples/make_body_match_picture.py OUT.png RESULT_DIR...
For each ``phorhum reconstruct`` folder (made with the body prior) a row: the input crop, the
albedo from the front and the back with the colour gains matched over the nearest seen surface
in 3D, then the same two matched in the body's rest frame (the default).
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

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    cfgs = (PhotoAlbedoConfig(body_match=False), PhotoAlbedoConfig())
    Image.fromarray(np.concatenate([row(d, configs=cfgs) for d in dirs], 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
