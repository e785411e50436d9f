"""Fit every 3rd example of data/fitset with MediaPipe's landmarks calibrated onto Anny's keypoints
(``FitConfig.landmark_calibration``: the median offsets in ``body/landmarks.py:
TORSO_AXIS_OFFSETS``, scaled) and print PA-MPJPE / MPJPE / IoUs / 2D error per view.

    .venv/bin/python examples/fit_calibration_experiment.py 0    # landmarks as detected
    .venv/bin/python examples/fit_calibration_experiment.py 1    # the fitter's default (0.5: half)
"""
import sys
from pathlib import Path

import torch

from phorhum_cli.body.evaluate import evaluate_dataset, summarise
from phorhum_cli.body.fit import FitConfig
from phorhum_cli.body.model import get_body

torch.set_num_threads(1)
cfg = FitConfig(landmark_calibration=float(sys.argv[1]))
rows = evaluate_dataset(get_body(), str(Path(__file__).resolve().parents[1] / "data" / "fitset"), stride=3, cfg=cfg)
s = summarise(rows)
for c in ("front", "side", "back", "all"):
    x = s[c]
    print(c, x["n"], "PA %.1f MPJPE %.1f IoU_pa %.3f IoU_depth %.3f 2D %.1f" % (
        x["pa_mpjpe_mm"], x["mpjpe_mm"], x["iou_pa"], x["iou_depth"], x["kp2d_px"]))
