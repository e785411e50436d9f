"""Natural standing poses for the Anny rig.

Anny's pose parameters are per-bone rotations about axes of the *body* frame (Z up, the
subject faces -Y, its left is +X), applied at each joint (probed: rotating ``upperarm01.L``
about +Y swings the wrist toward the body, about +X swings it backwards; ``lowerleg01`` about
+X bends the knee; ``spine03``/``neck01`` about Z twist the torso/head). Angles in radians.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class PoseParams:
    """One standing pose (radians). L/R arms mirror each other's Y/Z signs."""

    arm_down_l: float = 0.3
    """Lowering of the left arm from Anny's A-pose rest (0 = rest A-pose, 0.55 = hanging)."""
    arm_down_r: float = 0.3
    arm_swing_l: float = 0.0
    """Forward (-) / backward (+) swing of the upper arm."""
    arm_swing_r: float = 0.0
    elbow_l: float = 0.0
    """Elbow flexion (>= 0; the forearm comes forward and up)."""
    elbow_r: float = 0.0
    leg_spread: float = 0.0
    """Abduction of each leg (>= 0 apart, < 0 together)."""
    step: float = 0.0
    """Stride: the left leg goes forward by ``step`` and the right back by half (signed)."""
    knee: float = 0.0
    """Knee flexion of both legs."""
    torso_twist: float = 0.0
    head_turn: float = 0.0
    head_nod: float = 0.0
    """Head pitch (+ looks down)."""
    lean_fwd: float = 0.0
    lean_side: float = 0.0

    def to_dict(self) -> dict:
        return {k: round(float(v), 5) for k, v in asdict(self).items()}


def sample_pose(rng: np.random.Generator) -> PoseParams:
    """Draw a natural standing pose."""
    u = rng.uniform
    def elbow() -> float:
        return float(u(0.0, 0.25) if rng.random() < 0.5 else u(0.25, 1.3))
    arm_l = float(u(0.05, 0.5))
    sym = rng.random() < 0.5  # half the subjects hold both arms alike
    step = float(u(-0.35, 0.35)) if rng.random() < 0.4 else 0.0
    return PoseParams(
        arm_down_l=arm_l, arm_down_r=arm_l + float(u(-0.03, 0.03)) if sym else float(u(0.05, 0.5)),
        arm_swing_l=float(u(-0.3, 0.2)), arm_swing_r=float(u(-0.3, 0.2)),
        elbow_l=elbow(), elbow_r=elbow(),
        leg_spread=float(u(-0.03, 0.18)), step=step, knee=float(u(0.0, 0.12)),
        torso_twist=float(u(-0.3, 0.3)), head_turn=float(u(-0.5, 0.5)), head_nod=float(u(-0.15, 0.2)),
        lean_fwd=float(u(-0.05, 0.05)), lean_side=float(u(-0.05, 0.05)),
    )


def _rot(rotvec: tuple[float, float, float]) -> torch.Tensor:
    from phorhum_cli.body.deps import import_roma

    roma = import_roma()
    return roma.rotvec_to_rotmat(torch.tensor(rotvec, dtype=torch.float32))


def pose_rotvecs(pose: PoseParams) -> dict[str, list[float]]:
    """Rotation vector (radians, Anny's local-ref convention) of every bone a pose moves."""
    return {
        "upperarm01.L": [pose.arm_swing_l, pose.arm_down_l, 0.0],
        "upperarm01.R": [pose.arm_swing_r, -pose.arm_down_r, 0.0],
        "lowerarm01.L": [-pose.elbow_l, 0.0, 0.0],
        "lowerarm01.R": [-pose.elbow_r, 0.0, 0.0],
        "upperleg01.L": [-pose.step + 0.0, -pose.leg_spread, 0.0],
        "upperleg01.R": [0.5 * pose.step, pose.leg_spread, 0.0],
        "lowerleg01.L": [pose.knee + max(pose.step, 0.0) * 0.3, 0.0, 0.0],
        "lowerleg01.R": [pose.knee + max(-pose.step, 0.0) * 0.3, 0.0, 0.0],
        "spine03": [0.0, 0.0, pose.torso_twist],
        "neck01": [0.0, 0.0, 0.5 * pose.head_turn],
        "head": [pose.head_nod, 0.0, 0.5 * pose.head_turn],
        "root": [pose.lean_fwd, pose.lean_side, 0.0],
    }


def pose_matrices(pose: PoseParams, bone_labels: list[str]) -> torch.Tensor:
    """Return Anny pose parameters (1, bones, 4, 4) float32 for a pose."""
    P = torch.eye(4).repeat(1, len(bone_labels), 1, 1)  # (1, B, 4, 4)
    idx = {n: i for i, n in enumerate(bone_labels)}
    for name, rv in pose_rotvecs(pose).items():
        if name in idx:
            P[0, idx[name], :3, :3] = _rot(tuple(rv))
    return P
