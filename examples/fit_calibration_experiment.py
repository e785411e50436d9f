"""Experiment (not in the fitter): fit every 3rd example of data/fitset with MediaPipe's landmarks
shifted along their own torso axis by the median offsets examples/landmark_bias.py measured on the
training split (all views), or unshifted, and print PA-MPJPE / MPJPE / IoUs / 2D error per view.

    .venv/bin/python examples/fit_calibration_experiment.py 0    # as the fitter is
    .venv/bin/python examples/fit_calibration_experiment.py 1    # with the shift (0.5: half of it)
"""
import sys, json
import numpy as np
import torch
torch.set_num_threads(1)
import phorhum_cli.body.landmarks as L
import phorhum_cli.body.photo as P
from phorhum_cli.body.model import KEYPOINTS, get_body
from phorhum_cli.body.evaluate import evaluate_dataset, summarise
# along-axis offsets (torso lengths, + = up) to ADD to MediaPipe's keypoints: medians of true - MP
OFF = {"left_hip": -0.03, "right_hip": -0.03, "left_ankle": -0.025, "right_ankle": -0.025,
       "left_big_toe": -0.03, "right_big_toe": -0.025, "left_heel": -0.025, "right_heel": -0.03,
       "left_shoulder": -0.01, "right_shoulder": -0.015}
scale = float(sys.argv[1])
orig = L.detect_landmarks
def patched(crop, name="image"):
    lm = orig(crop, name)
    if scale == 0:
        return lm
    i = KEYPOINTS.index
    px = lm.pixels()
    sh = 0.5 * (px[i("left_shoulder")] + px[i("right_shoulder")]); hp = 0.5 * (px[i("left_hip")] + px[i("right_hip")])
    u = sh - hp; Lt = np.linalg.norm(u); u = u / max(Lt, 1e-6)
    ndc = lm.ndc.copy()
    for k, o in OFF.items():
        ndc[i(k)] += scale * o * Lt * u * 2.0 / lm.size
    lm.ndc = ndc
    return lm
L.detect_landmarks = patched
P.detect_landmarks = patched
body = get_body()
rows = evaluate_dataset(body, str(__import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "fitset"), stride=3)
s = summarise(rows)
for c in ("front", "side", "back", "all"):
    x = s[c]; print(c, x["n"], "PA %.1f MPJPE %.1f IoU_pa %.3f IoU_depth %.3f 2D %.1f" % (x["pa_mpjpe_mm"], x["mpjpe_mm"], x["iou_pa"], x["iou_depth"], x["kp2d_px"]))
