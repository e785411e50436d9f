"""Side views of generated people fitted as before 2026-12-18 (pose prior centred on Anny's
A-pose rest, weight 0.02, elbows free off their hinge axis) and with the default fitter (prior
centred on hanging arms, weight 0.05, elbow_offaxis 3): one row per person, the photo with the
default fit's overlay, then the true body, the old fit and the default fit, each turned 90
degrees (seen from the side of the camera's view, where arm depth shows).

Run: .venv/bin/python examples/make_arm_prior_picture.py OUT.png data/fitset INDEX...
"""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from make_fit_pictures import fitted_examples, side_views


def main() -> None:
    from PIL import Image

    from phorhum_cli.body.fit import FitConfig
    from phorhum_cli.body.model import get_body
    from phorhum_cli.body.params import body_of_example

    out, data, indices = Path(sys.argv[1]), Path(sys.argv[2]), [int(a) for a in sys.argv[3:]]
    body = get_body()
    before = replace(FitConfig(), prior_pose=(), w_pose=0.02, elbow_offaxis=1.0)
    rows = []
    for (ex, new, ov), (_, old, _) in zip(fitted_examples(body, data, indices),
                                         fitted_examples(body, data, indices, before)):
        views = [side_views(body.mesh(p), body.faces)[1] for p in (body_of_example(ex["meta"]), old.params, new.params)]
        rows.append(np.concatenate([ov, *views], axis=1))
    Image.fromarray(np.concatenate(rows, axis=0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
