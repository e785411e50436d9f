"""The body's names and frame, in a module of their own without torch: MediaPipe's landmarks are
mapped onto the keypoints (``body.landmarks``) in the torch-free detection process
(``detect.worker``) as well as in the fit, and ``body.params`` reads a body record without torch.
``body.model`` re-exports them."""
from __future__ import annotations

import numpy as np

KEYPOINTS: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
    "right_knee", "left_ankle", "right_ankle", "left_big_toe", "right_big_toe", "left_small_toe",
    "right_small_toe", "left_heel", "right_heel")
"""Keypoints of Anny's own regressor (``anny.keypoints.KeypointsRegressor.coco``): COCO-17 plus
COCO-WholeBody's six foot points (heels and toes, BlazePose 29-32)."""

ANNY_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Anny body frame (Z up, facing -Y) -> camera frame (y down): facing the camera, the person's
left hand on the image's right (same matrix as ``synth.scene.ANNY_TO_CAMERA``)."""

PHENOTYPES: tuple[str, ...] = ("gender", "age", "muscle", "weight", "height", "proportions")
"""Anny's phenotype labels, each in [0, 1]."""
