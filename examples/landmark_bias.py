"""MediaPipe landmarks vs the true projected Anny keypoints on generated examples, per view class:
for each keypoint MediaPipe saw (visibility > 0.5), the offset true - MediaPipe along the true
torso axis (hips -> shoulders, + = the true keypoint is higher) and across it, in torso lengths;
mean +- standard error and median. Means across the body are dominated by left/right swaps;
the medians are the systematic part (a candidate calibration for the body fit, not applied).

    .venv/bin/python examples/landmark_bias.py data/train 30     # every 30th training example
"""
import sys, glob, json
import numpy as np, cv2
from phorhum_cli import camera
from phorhum_cli.body.model import get_body, KEYPOINTS
from phorhum_cli.body.params import body_of_example
from phorhum_cli.body.landmarks import detect_landmarks
from phorhum_cli.errors import NoPersonError
from phorhum_cli.body import metrics as M
from phorhum_cli.synth.dataset import load_example
files = sorted(glob.glob(sys.argv[1] + "/shard-*/ex-*.npz"))[::int(sys.argv[2])]
body = get_body()
K = len(KEYPOINTS); rows = {c: [] for c in ("front", "side", "back")}
for f in files:
    ex = load_example(f); meta = ex["meta"]; true = body_of_example(meta)
    img = cv2.resize(ex["image"], (512, 512), interpolation=cv2.INTER_LINEAR)
    try:
        lm = detect_landmarks(img)
    except NoPersonError:
        continue
    kt = (camera.project_np(body.keypoints(true)) + 1) * 256  # (K, 2) px
    mp = lm.pixels()
    i = KEYPOINTS.index
    sh = 0.5 * (kt[i("left_shoulder")] + kt[i("right_shoulder")]); hp = 0.5 * (kt[i("left_hip")] + kt[i("right_hip")])
    u = sh - hp; L = np.linalg.norm(u); u = u / L; w = np.array([-u[1], u[0]])
    d = kt - mp
    off = np.stack([d @ u, d @ w], 1) / L  # (K, 2)
    ok = lm.visibility > 0.5
    off[~ok] = np.nan
    rows[M.view_class(true.rotation, true.translation)].append(off)
res = {}
for c, r in rows.items():
    if not r: continue
    a = np.array(r)  # (N, K, 2)
    print(f"== {c} n={len(r)}")
    for k in range(K):
        v = a[:, k, :]; v = v[~np.isnan(v[:, 0])]
        if len(v) < 3: continue
        m, se, md = v.mean(0), v.std(0) / np.sqrt(len(v)), np.median(v, 0)
        print(f"{KEYPOINTS[k]:16s} along {m[0]:+.3f}±{se[0]:.3f} (median {md[0]:+.3f})  across {m[1]:+.3f}±{se[1]:.3f} (median {md[1]:+.3f})  n={len(v)}")
