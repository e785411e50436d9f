"""Which part of the fitted body costs the most body IoU: fit every N-th example of data/fitset
as a photo is fitted, then put one part of the truth back at a time (the phenotype, the mean
phenotype, every bone, or one bone group) and print the Procrustes IoU against the true body.

    .venv/bin/python examples/fit_error_decomposition.py 3      # every 3rd of the 60 people
"""
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from phorhum_cli.body import metrics as M
from phorhum_cli.body.model import get_body
from phorhum_cli.body.params import BodyParams, body_of_example
from phorhum_cli.body.photo import fit_crop
from phorhum_cli.errors import NoPersonError
from phorhum_cli.synth.dataset import load_example

torch.set_num_threads(1)
GROUPS = {"arms": ["upperarm01.L", "upperarm01.R", "lowerarm01.L", "lowerarm01.R"],
          "legs": ["upperleg01.L", "upperleg01.R", "lowerleg01.L", "lowerleg01.R", "foot.L", "foot.R"],
          "spine": ["spine03", "spine01", "neck01", "head"]}
body = get_body()
files = sorted((Path(__file__).resolve().parents[1] / "data" / "fitset").glob("shard-*/ex-*.npz"))[::int(sys.argv[1])]
res = []
for f in files:
    ex = load_example(f)
    true = body_of_example(ex["meta"])
    try:
        fit, _, _ = fit_crop(body, cv2.resize(ex["image"], (512, 512), interpolation=cv2.INTER_LINEAR), None, f.stem)
    except NoPersonError:
        continue
    p, vt = fit.params, body.mesh(true)

    def iou(phenotype, rotvecs):
        v = body.mesh(BodyParams(phenotype=phenotype, bone_rotvecs=rotvecs, rotation=p.rotation, translation=p.translation))
        return M.body_iou(v, vt, body.faces, 60_000, align="procrustes")

    row = {"fit": iou(p.phenotype, p.bone_rotvecs), "true phenotype": iou(dict(true.phenotype), p.bone_rotvecs),
           "mean phenotype": iou({k: 0.5 for k in p.phenotype}, p.bone_rotvecs),
           "true pose": iou(p.phenotype, true.bone_rotvecs)}
    for g, bones in GROUPS.items():
        rv = dict(p.bone_rotvecs)
        rv.update({b: true.bone_rotvecs.get(b, [0.0] * 3) for b in bones})
        row[f"true {g}"] = iou(p.phenotype, rv)
    res.append(row)
    print(f.stem, M.view_class(true.rotation, true.translation), {k: round(v, 3) for k, v in row.items()}, flush=True)
for k in res[0]:
    print(f"{k:16s} {np.mean([r[k] for r in res]):.3f}")
