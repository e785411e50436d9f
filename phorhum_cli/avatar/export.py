"""An Avatar as glTF: its skeleton in the photo (bind) pose and clips of bone rotations."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .gltf import Clip, SkinnedMesh, Skeleton, glb_bytes, matrix_to_trs, write_glb
from .rig import Avatar


def local_transforms(world: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Bone world poses (..., J, 4, 4) -> each bone relative to its parent (the root: to the
    armature), (..., J, 4, 4)."""
    par = np.where(parents < 0, 0, parents)
    inv_parent = np.linalg.inv(world[..., par, :, :])
    local = inv_parent @ world
    local[..., parents < 0, :, :] = world[..., parents < 0, :, :]
    return local


def skeleton(avatar: Avatar) -> Skeleton:
    """The glTF skeleton of the avatar in its photo pose."""
    kin = avatar.kinematics
    t, q, s = matrix_to_trs(avatar.placement)
    return Skeleton(names=list(kin.names), parents=kin.parents.copy(),
                    local=local_transforms(avatar.photo_world, kin.parents),
                    inverse_bind=np.linalg.inv(avatar.placement @ avatar.photo_world),
                    armature_translation=t, armature_rotation=q, armature_scale=s)


def clip(avatar: Avatar, name: str, times: np.ndarray, world: np.ndarray, placements: list[np.ndarray],
         meta: dict | None = None) -> Clip:
    """A clip from bone world poses (T, J, 4, 4) and placements (T of (4, 4)) at ``times`` (T,)."""
    from scipy.spatial.transform import Rotation

    local = local_transforms(world, avatar.kinematics.parents)  # (T, J, 4, 4)
    T, J = local.shape[:2]
    rots = Rotation.from_matrix(local[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape(T, J, 4)
    trs = [matrix_to_trs(P) for P in placements]
    return Clip(name=name, times=np.asarray(times, np.float64), joint_rotations=rots,
                armature_translation=np.stack([x[0] for x in trs]), armature_rotation=np.stack([x[1] for x in trs]),
                meta=meta or {})


def avatar_glb(avatar: Avatar, clips: list[Clip] = (), extras: dict | None = None) -> bytes:
    """GLB bytes of the skinned avatar (albedo texture or vertex colours) and its clips."""
    mesh = SkinnedMesh(vertices=avatar.vertices, faces=avatar.faces, joints=avatar.joints, weights=avatar.weights,
                       colors=avatar.colors, uv=avatar.uv, texture_png=avatar.texture_png)
    ex = {"phorhum": {"frame": "Y-up like the result's meshes; bind pose = the photo pose",
                      "pose_convention": "Anny local-ref bone rotations", **avatar.stats}}
    if extras:
        ex["phorhum"].update(extras)
    return glb_bytes(mesh, skeleton(avatar), list(clips), extras=ex)


def write_avatar(avatar: Avatar, path: str | Path, clips: list[Clip] = (), extras: dict | None = None) -> Path:
    """Write the avatar (and clips) as a GLB, atomically."""
    return write_glb(path, avatar_glb(avatar, clips, extras))
