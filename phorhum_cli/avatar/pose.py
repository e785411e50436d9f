"""Poses of the avatar: named ones, a per-bone JSON file, a walk cycle, and Anny's forward
kinematics for them.

A pose is a dict of per-bone rotation vectors (radians) in Anny's ``local-ref`` convention,
the one ``body.json``'s ``bone_rotvecs`` use: each bone turns in world-aligned axes of the body
frame (Z up, +X the person's left, face toward -Y) about its head, carrying its children;
bones not named stay as in Anny's zero pose, an A-pose (upper arms ~48 degrees below
horizontal). The JSON file format::

    {"format": "phorhum-pose/1", "bone_rotvecs": {"upperarm01.L": [0, -0.8, 0], ...}}

(a bare ``{"upperarm01.L": [...], ...}`` mapping is accepted too).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError

POSE_FORMAT = "phorhum-pose/1"

ARM_DROP = 0.843
"""Angle (rad) of Anny's zero-pose upper arm below the horizontal (48.3 degrees, measured on
the mean body between the upperarm01 and lowerarm01 heads)."""


def _rot(axis: str, angle: float) -> np.ndarray:
    return {"x": np.array([1.0, 0, 0]), "y": np.array([0, 1.0, 0]), "z": np.array([0, 0, 1.0])}[axis] * angle


def _compose(*rotvecs) -> list[float]:
    """Rotation vector of R_1 @ R_2 @ ... (the last one applied first)."""
    from scipy.spatial.transform import Rotation

    r = Rotation.identity()
    for rv in rotvecs:
        r = r * Rotation.from_rotvec(np.asarray(rv, np.float64))
    return [float(x) for x in r.as_rotvec()]


def arms(raise_by: float) -> dict[str, list[float]]:
    """Both upper arms raised ``raise_by`` rad from the A-pose in the body's frontal plane
    (negative lowers them). Turning about -Y lifts the left arm (+X) and about +Y the right."""
    return {"upperarm01.L": [0.0, -raise_by, 0.0], "upperarm01.R": [0.0, raise_by, 0.0]}


def walk_pose(phase: float, stride: float = 0.45) -> dict[str, list[float]]:
    """The walk cycle at ``phase`` (rad; 2 pi per cycle of two steps): hips swing +-``stride``
    rad about the body's X axis (negative = forward, toward -Y), the knee of the swinging leg
    bends (positive X = natural knee flexion), the arms hang 0.6 rad lower than in the A-pose
    and swing against the legs with slightly bent elbows (negative X flexes an elbow)."""
    s, c = np.sin(phase), np.cos(phase)
    hip_l, hip_r = -stride * s, stride * s
    knee_l = 0.08 + 0.75 * max(0.0, c)
    knee_r = 0.08 + 0.75 * max(0.0, -c)
    down = 0.6
    return {
        "upperleg01.L": [hip_l, 0.0, 0.0], "upperleg01.R": [hip_r, 0.0, 0.0],
        "lowerleg01.L": [knee_l, 0.0, 0.0], "lowerleg01.R": [knee_r, 0.0, 0.0],
        "foot.L": [-0.5 * max(0.0, c) * 0.4, 0.0, 0.0], "foot.R": [-0.5 * max(0.0, -c) * 0.4, 0.0, 0.0],
        "upperarm01.L": _compose(_rot("x", 0.7 * stride * s), _rot("y", down)),
        "upperarm01.R": _compose(_rot("x", -0.7 * stride * s), _rot("y", -down)),
        "lowerarm01.L": [-0.25, 0.0, 0.0], "lowerarm01.R": [-0.25, 0.0, 0.0],
        "spine03": [0.0, 0.0, 0.08 * s],
    }


NAMED_POSES: dict[str, dict[str, list[float]]] = {
    "a-pose": {},
    "t-pose": arms(ARM_DROP),
    "arms-up": arms(ARM_DROP + 1.05),
    "walk": walk_pose(np.pi / 2),
}
"""Named target poses: ``a-pose`` is Anny's zero pose (the canonical pose other avatar tools
take), ``t-pose`` the upper arms horizontal, ``arms-up`` 60 degrees above horizontal,
``walk`` mid-stride (left leg forward, right arm forward)."""


def load_pose(spec: str | Path, bone_names: list[str]) -> tuple[str, dict[str, list[float]]]:
    """A target pose from a name in NAMED_POSES or a JSON file: -> (name, bone rotvecs);
    ConfigError for an unknown name, a malformed file or an unknown bone."""
    spec_s = str(spec)
    if spec_s in NAMED_POSES:
        return spec_s, {k: list(v) for k, v in NAMED_POSES[spec_s].items()}
    path = Path(spec_s)
    if not path.suffix.lower() == ".json" and not path.exists():
        raise ConfigError(f"unknown pose {spec_s!r}; use one of {', '.join(NAMED_POSES)} or a .json file of "
                          "per-bone rotation vectors")
    if not path.is_file():
        raise ConfigError(f"pose file {path} does not exist")
    try:
        rec = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"pose file {path} does not parse as JSON ({exc.msg if hasattr(exc, 'msg') else exc})") from None
    if isinstance(rec, dict) and "bone_rotvecs" in rec:
        if rec.get("format", POSE_FORMAT) != POSE_FORMAT:
            raise ConfigError(f"pose file {path}: format {rec.get('format')!r}, expected {POSE_FORMAT!r}")
        rec = rec["bone_rotvecs"]
    if not isinstance(rec, dict):
        raise ConfigError(f"pose file {path}: expected an object of bone name -> [rx, ry, rz] (radians)")
    return path.stem, validate_rotvecs(rec, bone_names, str(path))


def validate_rotvecs(rec: dict, bone_names: list[str], where: str) -> dict[str, list[float]]:
    """Check a bone -> rotation vector mapping; ConfigError naming the first bad entry."""
    known = set(bone_names)
    out = {}
    for name, rv in rec.items():
        if name not in known:
            close = [b for b in bone_names if b.split(".")[0] == str(name).split(".")[0]][:4]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"{where}: Anny has no bone {name!r}{hint}")
        try:
            v = [float(x) for x in rv]
        except (TypeError, ValueError):
            v = []
        if len(v) != 3 or not np.all(np.isfinite(v)):
            raise ConfigError(f"{where}: bone {name!r} needs a rotation vector of 3 finite numbers (radians), got {rv!r}")
        if np.linalg.norm(v) > 2 * np.pi:
            raise ConfigError(f"{where}: bone {name!r}: rotation of {np.linalg.norm(v):.1f} rad; give radians, not degrees")
        out[str(name)] = v
    return out


def interpolate(a: dict[str, list[float]], b: dict[str, list[float]], t: float) -> dict[str, list[float]]:
    """Per-bone slerp between two poses (bones missing from one are at rest there)."""
    from scipy.spatial.transform import Rotation, Slerp

    out = {}
    for name in set(a) | set(b):
        r = Rotation.from_rotvec(np.stack([np.asarray(a.get(name, [0, 0, 0]), float),
                                           np.asarray(b.get(name, [0, 0, 0]), float)]))
        out[name] = [float(x) for x in Slerp([0.0, 1.0], r)([t]).as_rotvec()[0]]
    return out


class Kinematics:
    """Anny's forward kinematics for one body shape: bone world poses and skinned vertices in
    Anny's body frame, for a batch of poses (built on ``AnnyBody``'s model)."""

    def __init__(self, body, phenotype: dict) -> None:
        from ..body.model import PHENOTYPES

        self.body = body
        m = body.model
        ph = body.phenotype_tensor(phenotype)  # (1, 6)
        with torch.no_grad():
            self.rest = body.rest(ph)
        self.phenotype = [float(phenotype.get(k, 0.5)) for k in PHENOTYPES]
        self.names: list[str] = list(body.bone_labels)
        self.parents = np.asarray([int(p) for p in m.bone_parents])
        self.parents[0] = -1

    def bone_poses(self, poses: list[dict]) -> tuple[np.ndarray, np.ndarray]:
        """poses: B dicts of rotvecs -> (world poses W (B, J, 4, 4), skinning transforms
        T = W P^-1 (B, J, 4, 4)), float64, Anny body frame."""
        P = torch.cat([self.body.pose_matrices(p) for p in poses])  # (B, J, 4, 4)
        with torch.no_grad():
            T, W = self.body.model.get_bone_transforms(P, self.rest["rest_bone_poses"])
        return W.double().cpu().numpy(), T.double().cpu().numpy()

    def vertices(self, pose: dict) -> np.ndarray:
        """Anny's own posed vertices (V, 3) for one pose (its own forward, with the torch skinning
        ``AnnyBody`` builds it with; its Warp skinning agrees to 1e-5 m, ``tests/body/test_model.py``),
        Anny body frame: the reference the avatar's skinning is checked against."""
        from ..body.model import PHENOTYPES

        with torch.no_grad():
            out = self.body.model(pose_parameters=self.body.pose_matrices(pose),
                                  phenotype_kwargs=dict(zip(PHENOTYPES, self.phenotype)))
        return out["vertices"][0].double().cpu().numpy()

    def rest_vertices(self) -> np.ndarray:
        """(V, 3) Anny's rest vertices for this shape (before any bone transform)."""
        return self.rest["rest_vertices"][0].double().cpu().numpy()
