"""Rigging with the Anny body: re-posing the fitted body alone with the avatar's code gives
Anny's own posed body; poses and pose files are checked."""
from __future__ import annotations

import json

import numpy as np
import pytest

from phorhum_cli.avatar.pose import NAMED_POSES, load_pose
from phorhum_cli.avatar.rig import FLIP, repose, rig_mesh, skinning_matrices
from phorhum_cli.avatar.skin import SkinConfig
from phorhum_cli.body.model import ANNY_TO_CAMERA, get_body
from phorhum_cli.body.params import BodyParams
from phorhum_cli.errors import ConfigError

PHOTO = BodyParams(phenotype={"gender": 0.3, "height": 0.6, "weight": 0.6},
                   bone_rotvecs={"upperarm01.L": [0.0, 0.45, 0.05], "upperarm01.R": [0.0, -0.5, 0.0],
                                 "lowerarm01.L": [-0.3, 0.0, 0.0], "upperleg01.L": [-0.2, 0.0, 0.05],
                                 "lowerleg01.L": [0.3, 0.0, 0.0], "spine03": [0.05, 0.0, 0.1]},
                   rotation=ANNY_TO_CAMERA @ np.array([[np.cos(0.2), -np.sin(0.2), 0], [np.sin(0.2), np.cos(0.2), 0],
                                                       [0, 0, 1]]),
                   translation=np.array([0.1, -0.05, 2.6]))


@pytest.fixture(scope="module")
def body():
    return get_body("cpu")


@pytest.fixture(scope="module")
def body_avatar(body):
    """The fitted body's own mesh rigged by the avatar code (transfer + smoothing + 4 weights)."""
    s = 2.8 / 2.6
    offset = np.array([0.0, 0.9, 2.8])
    v = (body.mesh(PHOTO) * s) @ FLIP + offset
    return rig_mesh(v, body.faces, body, PHOTO, s, offset, SkinConfig()), s, offset


def anny_posed(body, av, pose, placement):
    """Anny's own forward for ``pose``, placed by ``placement`` (Y-up)."""
    ref = av.kinematics.vertices(pose)
    return ref @ placement[:3, :3].T + placement[:3, 3]


def test_photo_pose_reproduces_the_mesh(body_avatar):
    av, _, _ = body_avatar
    M = skinning_matrices(av, av.photo_world, av.placement)
    assert np.abs(M - np.eye(4)).max() < 1e-9  # photo pose = bind pose: identity per bone
    assert av.joints.shape == (len(av.vertices), 4) and np.allclose(av.weights.sum(1), 1, atol=1e-5)


@pytest.mark.parametrize("name", ["a-pose", "walk", "t-pose"])
def test_reposed_body_matches_annys_own(body, body_avatar, name):
    """The body rigged by our transfer and re-posed by our code lies on Anny's own posed body.
    Errors come from keeping 4 of Anny's 9 weights and from smoothing them (measured, in
    metres of the real body: mean 0.37 / 0.37 / 0.69 mm, 99th percentile 5.3 / 4.9 / 13.3 mm,
    max 11 / 12 / 28 mm for a-pose / walk / t-pose, the largest at the armpits)."""
    av, s, _ = body_avatar
    (v,), (P,), _ = repose(av, [NAMED_POSES[name]], body)
    ref = anny_posed(body, av, NAMED_POSES[name], P)
    err = np.linalg.norm(v - ref, axis=1) / s  # metres of the real body
    assert err.mean() < 0.002 and np.percentile(err, 99) < 0.02 and err.max() < 0.04, (err.mean(), err.max())
    # and the target pose stands on the floor, facing +Z
    assert abs(ref[:, 1].min() - av.ground_gap) < 1e-6


def test_unsmoothed_exact_weights_match_to_float_precision(body):
    """With eight of Anny's nine influences and no smoothing, the transfer hands back Anny's
    weights and the re-posed body equals Anny's (median 1.4e-7 m, 95th percentile 0.5 mm,
    max 3 mm where the ninth weight is dropped): the kinematics are Anny's."""
    v = body.mesh(PHOTO) @ FLIP
    av = rig_mesh(v, body.faces, body, PHOTO, 1.0, np.zeros(3), SkinConfig(smooth_iterations=0, influences=8))
    (got,), (P,), _ = repose(av, [NAMED_POSES["walk"]], body)
    err = np.linalg.norm(got - anny_posed(body, av, NAMED_POSES["walk"], P), axis=1)
    assert np.median(err) < 1e-5 and np.percentile(err, 95) < 2e-3


def test_named_and_file_poses(tmp_path, body):
    names = list(body.bone_labels)
    assert load_pose("a-pose", names) == ("a-pose", {})
    p = tmp_path / "wave.json"
    p.write_text(json.dumps({"format": "phorhum-pose/1", "bone_rotvecs": {"upperarm01.R": [0, 1.2, 0]}}))
    assert load_pose(p, names) == ("wave", {"upperarm01.R": [0.0, 1.2, 0.0]})
    for bad, msg in [({"upperarm.R": [0, 1, 0]}, "no bone 'upperarm.R'"), ({"head": [0, 1]}, "3 finite numbers"),
                     ({"head": [0, 90, 0]}, "not degrees"), ([1, 2], "expected an object")]:
        p.write_text(json.dumps(bad))
        with pytest.raises(ConfigError, match=msg):
            load_pose(p, names)
    p.write_text("{not json")
    with pytest.raises(ConfigError, match="does not parse"):
        load_pose(p, names)
    with pytest.raises(ConfigError, match="unknown pose 'cartwheel'"):
        load_pose("cartwheel", names)


def test_pose_refit_recovers_a_bent_knee_and_stops_when_flat(body):
    """refine_pose turns the bones so that the body lies in a surface: the photo fit's knee bent
    0.35 rad too far is straightened back onto the true body's mesh (10.3 -> 0.9 mm). Stopping
    once the loss is flat (tol) takes fewer steps than the full 120 (100 here) and ends within
    0.5 mm of the full run."""
    from dataclasses import replace

    from phorhum_cli.avatar.refine import RefineConfig, refine_pose

    truth = body.mesh(PHOTO)
    bent = dict(PHOTO.bone_rotvecs, **{"lowerleg01.L": [0.65, 0.0, 0.0]})
    start = replace(PHOTO, bone_rotvecs=bent)
    full, st_full = refine_pose(body, start, truth, body.faces, 1.0, RefineConfig(tol=0.0))
    early, st = refine_pose(body, start, truth, body.faces, 1.0, RefineConfig())
    assert st_full["refine_steps"] == 120 and st["refine_steps"] < 120
    assert st_full["mesh_to_body_mm_after"] < 0.4 * st_full["mesh_to_body_mm_before"], st_full
    assert st["mesh_to_body_mm_after"] < st_full["mesh_to_body_mm_after"] + 0.5, (st, st_full)
    # the knee comes back most of the way from 0.65 toward the true 0.3 (the pull toward the
    # photo fit holds it at ~0.40 after 120 steps), and the early stop ends where the full run does
    knee, knee_full = early.bone_rotvecs["lowerleg01.L"][0], full.bone_rotvecs["lowerleg01.L"][0]
    assert abs(knee_full - 0.3) < 0.15 and abs(knee - knee_full) < 0.03, (knee, knee_full)
