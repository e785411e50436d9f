"""The Anny wrapper: its own skinning equals Anny's, placement and keypoints are consistent."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from phorhum_cli.body.model import ANNY_TO_CAMERA, KEYPOINTS, get_body
from phorhum_cli.body.params import BodyParams


@pytest.fixture(scope="module")
def body():
    return get_body("cpu")


@pytest.mark.parametrize("anny_skinning", ["lbs", "warp_lbs"])
def test_skinning_matches_anny(body, anny_skinning):
    """Our torch skinning reproduces Anny's own forward, with its torch skinning (what the
    wrapper builds Anny with: no Warp on the fit's path) and with its default Warp skinning, to
    1e-5 m."""
    rv = {"upperarm01.L": [-0.3, 0.4, 0.1], "lowerarm01.R": [-1.0, 0.0, 0.0], "upperleg01.L": [0.3, 0.0, 0.1],
          "spine03": [0.0, 0.0, 0.3]}
    ph = {"gender": 0.2, "age": 0.7, "muscle": 0.6, "weight": 0.3, "height": 0.8, "proportions": 0.4}
    P = body.pose_matrices(rv)
    body.model.set_skinning_method(anny_skinning)
    try:
        with torch.no_grad():
            ref = body.model(pose_parameters=P, phenotype_kwargs={k: float(v) for k, v in ph.items()})["vertices"][0]
            ours = body.forward(body.phenotype_tensor(ph), P, torch.eye(3)[None], torch.zeros(1, 3)).vertices[0]
    finally:
        body.model.set_skinning_method("lbs")
    assert float((ref - ours).abs().max()) < 1e-5


def test_the_body_is_built_without_warp():
    """Building the body (and fitting it) does not import Warp: its import is ~0.7 s of pure
    Python on the fit's path (the body field imports it later, for its kernel)."""
    import subprocess
    import sys

    code = ("import sys; from phorhum_cli.body.model import get_body; b = get_body('cpu'); "
            "print(b.model._skinning_method.__module__, 'warp' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == "False"


def test_subset_rest_model_matches_the_full_body(body):
    """The fit's fast path (rest blend and skinning of a vertex subset only) gives the same
    vertices as the full forward, to 1e-6 m, and the same gradient of a loss on them."""
    rv = {"upperarm01.L": [-0.3, 0.4, 0.1], "lowerleg01.R": [0.6, 0.0, 0.0]}
    P = body.pose_matrices(rv)
    R, t = torch.eye(3)[None], torch.tensor([[0.1, -0.2, 2.5]])
    subset = torch.tensor([5, 17, 400, 2048, 9000, 13000])
    grads = []
    for fast in (False, True):
        ph = body.phenotype_tensor({"gender": 0.3, "muscle": 0.7, "weight": 0.6, "height": 0.4}).requires_grad_(True)
        if fast:
            v = body.pose_rest(body.rest(ph, subset), P, R, t, keypoints=False).vertices
        else:
            v = body.forward(ph, P, R, t).vertices[:, subset]
        (v ** 2).sum().backward()
        grads.append((v.detach(), ph.grad.clone()))
    assert grads[1][0].shape == (1, 6, 3)
    assert float((grads[0][0] - grads[1][0]).abs().max()) < 1e-6
    assert float((grads[0][1] - grads[1][1]).abs().max()) < 1e-4 * float(grads[0][1].abs().max())
    with pytest.raises(ValueError):
        body.pose_rest(body.rest(ph.detach(), subset), P, R, t)  # a subset model has no keypoints


def test_placement_and_keypoints(body):
    """x_cam = R x_anny + t; a person facing the camera has the left shoulder on the image's right,
    the head above the feet (y down), 23 keypoints."""
    p = BodyParams(phenotype={}, bone_rotvecs={}, rotation=ANNY_TO_CAMERA, translation=np.array([0.0, 0.0, 2.8]))
    k = body.keypoints(p)
    assert k.shape == (len(KEYPOINTS), 3) == (23, 3)
    ls, rs = k[KEYPOINTS.index("left_shoulder")], k[KEYPOINTS.index("right_shoulder")]
    nose, ankle = k[KEYPOINTS.index("nose")], k[KEYPOINTS.index("left_ankle")]
    assert ls[0] > rs[0] + 0.25  # shoulders ~0.3-0.4 m apart
    assert ankle[1] - nose[1] > 1.3  # y down: ankles ~1.4-1.6 m below the nose
    assert nose[2] < ls[2]  # the nose is nearer the camera than the shoulders
    v = body.mesh(p)
    assert abs(v[:, 2].mean() - 2.8) < 0.2  # Anny's origin is near, not at, the body's centre


def test_body_features_are_pose_independent(body):
    """The same body point has the same rest-pose coordinate under two poses."""
    from phorhum_cli.body.field import BodySDF, canonical_coordinates, vertex_normals

    can = canonical_coordinates(body)
    idx = np.arange(0, body.n_vertices, 997)
    got = []
    for rv in ({}, {"upperarm01.L": [-0.6, 0.8, 0.0], "lowerarm01.L": [-1.2, 0, 0], "upperleg01.R": [0.5, 0, 0]}):
        v = body.mesh(BodyParams(phenotype={}, bone_rotvecs=rv))
        n = vertex_normals(v, body.faces)
        f = BodySDF(v, body.faces, can).features(torch.tensor(v[idx] + 0.003 * n[idx], dtype=torch.float32))
        assert float(f[:, 0].abs().max()) < 0.0035  # 3 mm outside the surface
        got.append(f[:, 4:7].numpy())
    err = np.linalg.norm(got[0] - got[1], axis=1)
    # where a bent limb brings another body part within 3 mm (elbow crease) the nearest point moves
    assert np.median(err) < 1e-4 and np.percentile(err, 90) < 0.002
    assert np.median(np.linalg.norm(got[0] - can[idx], axis=1)) < 0.002
