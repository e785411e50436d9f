"""``phorhum-body/1`` records: round trip, malformed input, the synth body of old datasets."""
from __future__ import annotations

import json

import numpy as np
import pytest

from phorhum_cli.body.params import BODY_FORMAT, BodyParams, body_of_example, read_body
from phorhum_cli.errors import ConfigError


def test_round_trip(tmp_path):
    p = BodyParams(phenotype={"gender": 0.3, "height": 0.6}, bone_rotvecs={"head": [0.1, 0.0, -0.2]},
                   rotation=np.eye(3), translation=np.array([0.1, -0.2, 2.9]))
    f = tmp_path / "body.json"
    f.write_text(json.dumps(p.to_json()))
    q, rec = read_body(f)
    assert rec["format"] == BODY_FORMAT
    assert q.phenotype == p.phenotype and q.bone_rotvecs == p.bone_rotvecs
    np.testing.assert_allclose(q.translation, p.translation)


@pytest.mark.parametrize("text", ["{", "[]", '{"format": "other"}',
                                  '{"format": "phorhum-body/1", "phenotype": {}, "bone_rotvecs": {"head": [1, 2]},'
                                  ' "rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,1]}'])
def test_malformed(tmp_path, text):
    f = tmp_path / "body.json"
    f.write_text(text)
    with pytest.raises(ConfigError):
        read_body(f)


def test_old_meta_rebuilds_the_same_body():
    """An example written before meta['body'] existed rebuilds its body from pose/phenotype/placement."""
    from phorhum_cli.body.model import get_body
    from phorhum_cli.synth.pose import PoseParams, pose_rotvecs

    pose = PoseParams(arm_down_l=0.41234, elbow_r=0.8, step=0.2, torso_twist=-0.1, lean_fwd=0.03)
    R = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    ph = {"gender": 0.9, "age": 0.6, "muscle": 0.5, "weight": 0.4, "height": 0.5, "proportions": 0.5}
    new = {"body": {**BodyParams(ph, pose_rotvecs(pose), R, np.array([0, 0, 2.8])).to_json()}}
    old = {"pose": pose.to_dict(), "phenotype": ph,
           "placement": {"rotation": R.tolist(), "translation": [0.0, 0.0, 2.8]}}
    body = get_body()
    va, vb = body.mesh(body_of_example(new)), body.mesh(body_of_example(old))
    assert np.abs(va - vb).max() < 1e-4
    with pytest.raises(ConfigError):
        body_of_example({"index": 3})
