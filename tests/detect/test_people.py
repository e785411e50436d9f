"""The process's one MediaPipe Pose graph gives what a fresh graph gives."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from phorhum_cli.detect import people
from phorhum_cli.io.images import load_image

REPO_EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_the_shared_pose_graph_is_built_once_and_matches_fresh_graphs():
    mp = people._mp()
    photo = load_image(REPO_EXAMPLES / "pifu_ryota.png")
    other = np.ascontiguousarray(load_image(REPO_EXAMPLES / "skimage_camera.png")[::2, ::2])
    with people.pose_graph(mp) as shared:
        first = [people._pose(img, shared) for img in (photo, other, photo)]
    with people.pose_graph(mp) as again:
        assert again is shared  # one graph per process
    for img, (lm, mask) in zip((photo, other, photo), first):
        with mp.solutions.pose.Pose(static_image_mode=True, enable_segmentation=True, model_complexity=1,
                                    min_detection_confidence=0.5) as fresh:
            lm0, mask0 = people._pose(img, fresh)
        assert lm is not None and lm.shape == (33, 4)
        # static images: a call does not depend on the ones before it, bit for bit
        np.testing.assert_array_equal(lm, lm0)
        np.testing.assert_array_equal(mask, mask0)
    # the same photo twice through the shared graph, with another photo between them
    np.testing.assert_array_equal(first[0][0], first[2][0])
