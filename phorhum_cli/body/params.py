"""A body's parameters and its JSON record (format ``phorhum-body/1``).

The same record describes a body that ``phorhum fit`` found in a photo and the true body of a
generated example (``phorhum synth`` stores it in each example's meta as ``meta["body"]``), so
fits can be scored against the truth and later models can train on bodies.

    {"format": "phorhum-body/1",
     "phenotype": {"gender": g, "age": a, "muscle": m, "weight": w, "height": h, "proportions": p},
     "bone_rotvecs": {"upperarm01.L": [rx, ry, rz], ...},   # radians, Anny local-ref convention
     "rotation": 3x3, "translation": [tx, ty, tz],         # x_cam = R @ x_anny + t (metres)
     "frame": "...", ...}                                     # + fit diagnostics for fits
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from .constants import ANNY_TO_CAMERA, PHENOTYPES

BODY_FORMAT = "phorhum-body/1"

FRAME_NOTE = ("x_cam = rotation @ x_anny + translation; camera frame of phorhum_cli.camera (camera at the "
              "origin looking down +z, x right, y down, metres); Anny frame Z up, +X the person's left, "
              "face toward -Y; bone_rotvecs in Anny's local-ref convention (world-aligned axes about each "
              "bone's head)")

ANNY_FORWARD = np.array([0.0, -1.0, 0.0])
"""The way an Anny body faces, in its own frame (FRAME_NOTE)."""


@dataclass
class BodyParams:
    """Shape, pose and placement of one Anny body."""

    phenotype: dict[str, float]
    """Anny phenotype values in [0, 1] by label (PHENOTYPES)."""
    bone_rotvecs: dict[str, list[float]]
    """Rotation vector (3,) per posed bone; bones not listed are at rest."""
    rotation: np.ndarray = field(default_factory=lambda: ANNY_TO_CAMERA.copy())
    """(3, 3) rotation from the Anny body frame to the camera frame."""
    translation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 2.8]))
    """(3,) metres."""

    @property
    def forward(self) -> np.ndarray:
        """(3,) unit: the way the body faces, in the camera frame."""
        return np.asarray(self.rotation, np.float64) @ ANNY_FORWARD

    def to_json(self) -> dict:
        return {"format": BODY_FORMAT,
                "phenotype": {k: float(self.phenotype[k]) for k in PHENOTYPES if k in self.phenotype},
                "bone_rotvecs": {k: [float(x) for x in v] for k, v in self.bone_rotvecs.items()},
                "rotation": np.asarray(self.rotation, float).tolist(),
                "translation": [float(x) for x in np.asarray(self.translation).ravel()],
                "frame": FRAME_NOTE}

    @classmethod
    def from_json(cls, rec: dict, where: str = "body record") -> "BodyParams":
        """Parse a ``phorhum-body/1`` record; ConfigError naming ``where`` if it is malformed."""
        if not isinstance(rec, dict) or rec.get("format") != BODY_FORMAT:
            got = rec.get("format") if isinstance(rec, dict) else type(rec).__name__
            raise ConfigError(f"{where}: not a {BODY_FORMAT} record (format {got!r}); "
                              "write one with `phorhum fit IMAGE -o DIR`")
        try:
            ph = {k: float(v) for k, v in rec["phenotype"].items()}
            rv = {str(k): [float(x) for x in v] for k, v in rec["bone_rotvecs"].items()}
            R = np.asarray(rec["rotation"], np.float64).reshape(3, 3)
            t = np.asarray(rec["translation"], np.float64).reshape(3)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ConfigError(f"{where}: malformed {BODY_FORMAT} record ({exc}); "
                              "regenerate it with `phorhum fit` or `phorhum synth`") from None
        if any(len(v) != 3 for v in rv.values()) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise ConfigError(f"{where}: bone rotations must be 3-vectors and the placement finite")
        return cls(phenotype=ph, bone_rotvecs=rv, rotation=R, translation=t)


def read_body(path: str | Path) -> tuple[BodyParams, dict]:
    """Read ``body.json``: (BodyParams, the whole record)."""
    from ..io.jsonfile import read_json

    path = Path(path)
    rec = read_json(path, ConfigError, "body file", "write one with `phorhum fit IMAGE -o DIR`")
    return BodyParams.from_json(rec, str(path)), rec


def body_of_example(meta: dict) -> BodyParams:
    """The true body of a generated example from its meta.

    Examples written since the body record exists carry ``meta["body"]`` (exact floats). Older
    datasets carry the pose parameters, phenotype and placement rounded to 5-6 decimals; the
    body is rebuilt from those (vertices within ~1e-5 m of the rendered body).
    """
    if "body" in meta:
        return BodyParams.from_json(meta["body"], f"example {meta.get('index', '?')}")
    try:
        from ..synth.pose import PoseParams, pose_rotvecs

        pose = PoseParams(**meta["pose"])
        pl = meta["placement"]
        return BodyParams(phenotype={k: float(v) for k, v in meta["phenotype"].items()},
                          bone_rotvecs=pose_rotvecs(pose),
                          rotation=np.asarray(pl["rotation"], np.float64),
                          translation=np.asarray(pl["translation"], np.float64))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"example {meta.get('index', '?')}: no body record and no pose/phenotype/placement "
                          f"in its meta ({exc}); regenerate the dataset with `phorhum synth`") from None


def dump_json(rec: dict) -> str:
    return json.dumps(rec, indent=1)
