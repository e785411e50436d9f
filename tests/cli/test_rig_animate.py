"""`phorhum rig` and `phorhum animate` end to end on a result folder built from the Anny body
(its surface the body 1 cm inflated), and every bad input: exit 2, one line, nothing written."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

PHORHUM = [sys.executable, "-m", "phorhum_cli"]


def run(*args):
    return subprocess.run([*PHORHUM, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"})


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    from phorhum_cli.body.model import ANNY_TO_CAMERA, get_body
    from phorhum_cli.body.params import BodyParams
    from phorhum_cli.avatar.skin import vertex_normals
    from phorhum_cli.io.meshes import camera_to_upright, write_mesh

    body = get_body("cpu")
    p = BodyParams(phenotype={}, bone_rotvecs={"upperarm01.L": [0, 0.4, 0], "upperarm01.R": [0, -0.4, 0]},
                   rotation=ANNY_TO_CAMERA, translation=np.array([0.0, 0.0, 2.5]))
    s = 2.8 / 2.5
    v = body.mesh(p) * s
    v = v + 0.01 * vertex_normals(v, body.faces)
    d = tmp_path_factory.mktemp("res") / "person"
    d.mkdir()
    up, offset = camera_to_upright(v)
    write_mesh(d / "mesh_albedo.glb", up, body.faces, np.full((len(v), 3), 0.6))
    np.savez(d / "surface.npz", vertices=v.astype(np.float32), faces=body.faces.astype(np.int32),
             albedo=np.full((len(v), 3), 0.6, np.float32))
    (d / "result.json").write_text(json.dumps({"format": "phorhum-result/1", "files": {"surface": "surface.npz"},
                                               "upright_offset": offset.tolist()}))
    rec = p.to_json()
    rec.update(upright_offset=offset.tolist(), glb_depth_scale=s)
    (d / "body.json").write_text(json.dumps(rec))
    return d, up


def test_rig_writes_a_skinned_avatar(result):
    import pygltflib
    import trimesh

    from phorhum_cli.avatar.gltf import node_world, read_skinned_glb
    from phorhum_cli.avatar.skin import skin

    d, up = result
    r = run("rig", d)
    assert r.returncode == 0, r.stderr
    assert f"avatar: {d / 'avatar.glb'}" in r.stderr.splitlines()  # the whole path, whatever the table's width
    g = pygltflib.GLTF2().load(str(d / "avatar.glb"))
    assert len(g.skins[0].joints) == 104 and g.nodes[g.skins[0].joints[0]].name == "root"
    assert trimesh.load(d / "avatar.glb", force="mesh").vertices.shape == up.shape
    a = read_skinned_glb(d / "avatar.glb")
    assert a["joints"].shape == (len(up), 4) and np.allclose(a["weights"].sum(1), 1, atol=1e-5)
    S = node_world(a["local"], a["parents"])[a["joint_nodes"]] @ a["inverse_bind"]
    # the glTF's own skeleton in its bind pose gives back the reconstructed mesh
    assert np.abs(skin(a["vertices"], a["joints"], a["weights"], S) - up).max() < 1e-5
    assert json.loads((d / "result.json").read_text())["files"]["avatar"] == "avatar.glb"
    r = run("rig", d)
    assert r.returncode == 2 and "--overwrite" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_animate_writes_pose_clip_and_strip(result, tmp_path):
    import trimesh
    from PIL import Image

    d, up = result
    if not (d / "avatar.glb").exists():
        assert run("rig", d).returncode == 0
    out = tmp_path / "tpose"
    r = run("animate", d, "--pose", "t-pose", "-o", out)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["animate.json", "animation.glb", "pose.json", "posed.glb", "strip.png"]
    m = trimesh.load(out / "posed.glb", force="mesh")
    assert abs(m.bounds[0][1]) < 0.02  # standing on the floor
    assert m.extents[0] > 1.6 > np.ptp(up[:, 0])  # arms out: wider than in the photo
    rec = json.loads((out / "animate.json").read_text())
    assert rec["frames"] == 100 and rec["duration_s"] > 4  # 1 s in, 0.5 s hold, 0.4 s + 2 x 1.1 s walk at 24 fps
    assert Image.open(out / "strip.png").size == (6 * 320, 2 * 320)
    import pygltflib

    g = pygltflib.GLTF2().load(str(out / "animation.glb"))
    assert len(g.animations) == 1 and len(g.animations[0].channels) > 10
    # the Khronos glTF validator finds nothing to complain about in the skinned files
    reports = khronos_validate(d / "avatar.glb", out / "animation.glb", out / "posed.glb")
    for rep in reports:
        assert rep["errors"] == 0, rep
    assert all(rep["warnings"] == 0 and rep["infos"] == 0 for rep in reports[:2]), reports[:2]


def khronos_validate(*files):
    """Reports of the Khronos glTF-Validator (npm gltf-validator, installed by `make test` into
    .venv/node) for GLB files: one dict per file (errors, warnings, infos, hints, messages)."""
    import shutil
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    modules = [p for p in [*os.environ.get("NODE_PATH", "").split(os.pathsep), str(root / ".venv/node/node_modules")]
               if p and (Path(p) / "gltf-validator").is_dir()]
    if shutil.which("node") is None or not modules:
        pytest.skip("the glTF validator is installed by `make test` (node + npm gltf-validator in .venv/node)")
    r = subprocess.run(["node", str(root / "tests/tools/gltf_validate.js"), *map(str, files)], capture_output=True,
                       text=True, env={**os.environ, "NODE_PATH": modules[0]}, timeout=120)
    assert r.returncode == 0, r.stderr
    return [json.loads(line) for line in r.stdout.splitlines() if line.strip()]


@pytest.mark.parametrize("case", ["not_result", "no_body", "bad_pose", "bad_bone", "exists"])
def test_animate_bad_input(result, tmp_path, case):
    d, _ = result
    out = tmp_path / "o"
    args = [d, "--pose", "a-pose", "-o", out]
    if case == "not_result":
        args[0] = tmp_path
    elif case == "no_body":
        nb = tmp_path / "nobody"
        nb.mkdir()
        for f in ("result.json", "surface.npz"):
            (nb / f).write_bytes((d / f).read_bytes())
        args[0] = nb
    elif case == "bad_pose":
        args[2] = "cartwheel"
    elif case == "bad_bone":
        pj = tmp_path / "p.json"
        pj.write_text(json.dumps({"elbow.L": [0, 0, 1]}))
        args[2] = pj
    else:
        out.mkdir()
        (out / "keep.txt").write_text("mine")
    r = run("animate", *args)
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error:")
    if case == "exists":
        assert [p.name for p in out.iterdir()] == ["keep.txt"]
    else:
        assert not out.exists()
