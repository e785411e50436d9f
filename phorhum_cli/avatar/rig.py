"""A reconstruction rigged with its fitted Anny body: skinning weights, skeleton, re-posing.

Frames. The result's meshes are Y-up (``upright = F @ camera + offset``, F = diag(1, -1, -1))
and depth-normalised: the network reconstructs everyone "as if at 2.8 m", so the fitted body
(``x_cam = R @ x_anny + t``) sits in the mesh frame scaled by ``s = body.json's
glb_depth_scale`` (2.8 / t_z) about the camera. The body frame maps into the avatar's frame by
the similarity

    upright = M @ x_anny,   M = [s F R | s F t + offset],

which the glTF armature node carries; the joints below it are Anny's bones with their rigid
world poses W (Anny's forward kinematics). Re-posing bone c from the photo pose W_c to W'_c
under a new placement M' moves a vertex by ``M' W'_c W_c^-1 M^-1``, blended by its weights.

Target poses stand canonically: upright, facing +Z (the viewer), on y = 0, the body's root above where it stood in the photo; only the photo pose keeps the
photo's placement (its slight turn and lean).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .cut import CutConfig, body_part_labels, cut_fused_arms, part_bones, part_seams, separate_weights
from .pose import Kinematics
from .refine import RefineConfig, refine_pose
from .skin import SkinConfig, Transfer, dense_weights, top_influences, transfer_weights, weld

log = logging.getLogger(__name__)

FLIP = np.diag([1.0, -1.0, -1.0])
"""Camera frame (y down, z forward) -> the Y-up frame of the result's meshes."""


@dataclass
class Avatar:
    """A rigged reconstruction in its photo pose (the glTF bind pose)."""

    vertices: np.ndarray
    """(V, 3) float64: the mesh in the result's Y-up frame, photo pose."""
    faces: np.ndarray
    """(F, 3) int64."""
    joints: np.ndarray
    """(V, 4) int64: bone indices (Anny's bone order)."""
    weights: np.ndarray
    """(V, 4) float32, rows summing to 1."""
    kinematics: Kinematics
    """Anny's skeleton for the fitted shape."""
    photo_pose: dict
    """Bone rotation vectors of the fit (body.json ``bone_rotvecs``)."""
    photo_world: np.ndarray
    """(J, 4, 4) bone world poses W of the photo pose, Anny body frame."""
    placement: np.ndarray
    """(4, 4) similarity M of the photo pose: upright = M @ x_anny."""
    scale: float
    """Depth-normalisation scale s in M."""
    ground_gap: float = 0.0
    """Height of the fitted body's lowest point above the mesh's in the photo pose (m): shoes
    and hems reach below the body; target poses keep the mesh, not the body, on the floor."""
    colors: np.ndarray | None = None
    """(V, 3) float albedo per vertex, or None (textured)."""
    uv: np.ndarray | None = None
    """(V, 2) atlas coordinates (v up), or None."""
    texture_png: bytes | None = None
    """PNG bytes of the albedo atlas, or None."""
    transfer: Transfer | None = None
    stats: dict = field(default_factory=dict)
    source: np.ndarray | None = None
    """(V,) int64: the input mesh's vertex each avatar vertex copies (avatar.cut)."""
    cap: np.ndarray | None = None
    """(V,) int64: the cap (avatar.cut) a vertex belongs to, -1 for the input's surface."""

    @property
    def bone_names(self) -> list[str]:
        return self.kinematics.names

    def texture(self) -> np.ndarray | None:
        """(H, W, 3) float albedo atlas in [0, 1], or None (vertex colours)."""
        if self.uv is None or self.texture_png is None:
            return None
        import io

        from PIL import Image

        return np.asarray(Image.open(io.BytesIO(self.texture_png)).convert("RGB"), np.float32) / 255.0

    def vertex_colors(self) -> np.ndarray:
        """(V, 3) float albedo per vertex (sampled from the atlas when textured)."""
        if self.colors is not None:
            return np.asarray(self.colors, np.float64)
        if self.uv is None or self.texture_png is None:
            return np.full((len(self.vertices), 3), 0.7)
        import io

        from PIL import Image

        tex = np.asarray(Image.open(io.BytesIO(self.texture_png)).convert("RGB"), np.float64) / 255.0
        H, W = tex.shape[:2]
        x = np.clip(self.uv[:, 0] * W - 0.5, 0, W - 1)
        y = np.clip((1.0 - self.uv[:, 1]) * H - 0.5, 0, H - 1)
        return tex[np.round(y).astype(int), np.round(x).astype(int)]


def similarity(rotation: np.ndarray, translation: np.ndarray, scale: float, offset: np.ndarray) -> np.ndarray:
    """(4, 4) M with upright = M @ x_anny for x_cam = R x_anny + t, scaled by s, flipped Y-up."""
    M = np.eye(4)
    M[:3, :3] = scale * FLIP @ np.asarray(rotation, np.float64)
    M[:3, 3] = scale * FLIP @ np.asarray(translation, np.float64).reshape(3) + np.asarray(offset, np.float64)
    return M


def rig_mesh(vertices: np.ndarray, faces: np.ndarray, body, params, scale: float, offset: np.ndarray,
             cfg: SkinConfig = SkinConfig(), cut: CutConfig = CutConfig()) -> Avatar:
    """Rig a Y-up mesh (V, 3) / (F, 3) that overlays the body ``params`` placed by ``scale`` and
    ``offset`` (see the module docstring): cut arms fused to the body off it (avatar.cut),
    transfer weights, keep four per vertex. The avatar's vertices are the input's, then the
    cut's duplicates and caps (``Avatar.source`` maps them to the input's)."""
    t0 = time.perf_counter()
    kin = Kinematics(body, params.phenotype)
    M = similarity(params.rotation, params.translation, scale, offset)
    W, T = kin.bone_poses([params.bone_rotvecs])
    bw = dense_weights(body.lbs_indices.cpu().numpy(), body.lbs_weights.cpu().numpy(), len(kin.names))
    bv = body_vertices(kin, T[0], body) @ M[:3, :3].T + M[:3, 3]  # (B, 3) Y-up, photo pose
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    inv, n = weld(v)
    labels = body_labels = None
    source, cap_mask, cut_stats = np.arange(len(v)), np.full(len(v), -1, np.int64), {}
    if cut.enabled:
        body_labels = body_part_labels(kin.names, kin.parents, bw)
        c = cut_fused_arms(v, f, inv, n, bv, body.faces, body_labels, float(scale), cut)
        v, f, inv, n = c.vertices, c.faces, c.welded, len(c.welded_vertices)
        labels, source, cap_mask, cut_stats = c.welded_labels, c.source, c.cap, c.stats
    wv = np.zeros((n, 3))
    wv[inv] = v
    tr = transfer_weights(wv, inv[f], bv, body.faces, bw, cfg, labels=labels, body_labels=body_labels)
    if cut.enabled:
        tr.weights = separate_weights(tr.weights, wv, labels, part_bones(kin.names, kin.parents),
                                      part_seams(bv, body.faces, body_labels), float(scale), cut)
    idx, w = top_influences(tr.weights, cfg.influences)
    secs = time.perf_counter() - t0
    stats = {"vertices": int(len(v)), "welded_vertices": n, "matched_fraction": float(tr.matched[inv].mean()),
             "median_body_distance_m": float(np.median(tr.distance)), "rig_seconds": round(secs, 3),
             **({"cut": cut_stats} if cut_stats else {})}
    log.info("rig: %s", stats)
    return Avatar(vertices=v, faces=f, joints=idx[inv], weights=w[inv], kinematics=kin, source=source, cap=cap_mask,
                  photo_pose={k: list(x) for k, x in params.bone_rotvecs.items()}, photo_world=W[0],
                  placement=M, scale=float(scale), ground_gap=float(bv[:, 1].min() - v[:, 1].min()),
                  transfer=tr, stats=stats)


def body_vertices(kin: Kinematics, transforms: np.ndarray, body) -> np.ndarray:
    """The fitted body's vertices (B, 3) in the Anny frame for skinning transforms (J, 4, 4)
    (Anny's own weights, all nine influences: the same sum as ``AnnyBody``'s skinning)."""
    from .skin import skin

    return skin(kin.rest_vertices(), body.lbs_indices.cpu().numpy(), body.lbs_weights.cpu().numpy(), transforms)


def canonical_placement(avatar: Avatar, world: np.ndarray, transforms: np.ndarray, body) -> np.ndarray:
    """(4, 4) placement M' of a target pose (bone world poses and skinning transforms, each
    (J, 4, 4)): upright, facing +Z, the body's lowest point on y = 0, its root bone's head over
    the photo pose's."""
    from ..body.model import ANNY_TO_CAMERA

    M = np.eye(4)
    M[:3, :3] = avatar.scale * FLIP @ ANNY_TO_CAMERA
    root_photo = (avatar.placement @ np.append(avatar.photo_world[0, :3, 3], 1.0))[:3]
    root_new = M[:3, :3] @ world[0, :3, 3]
    low = (body_vertices(avatar.kinematics, transforms, body) @ M[:3, :3].T)[:, 1].min()
    M[:3, 3] = [root_photo[0] - root_new[0], avatar.ground_gap - low, root_photo[2] - root_new[2]]
    return M


def skinning_matrices(avatar: Avatar, world: np.ndarray, placement: np.ndarray) -> np.ndarray:
    """(J, 4, 4) per-bone transforms of the avatar's Y-up frame from the photo pose to bone
    world poses ``world`` (J, 4, 4) under ``placement`` M': M' W' W^-1 M^-1."""
    return placement @ world @ np.linalg.inv(avatar.photo_world) @ np.linalg.inv(avatar.placement)


def repose(avatar: Avatar, poses: list[dict], body, placements: list[np.ndarray] | None = None,
           canonical: bool = True) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """The avatar in each of ``poses`` (dicts of bone rotvecs): -> (vertices (V, 3) per pose,
    placement M' per pose, bone world poses (B, J, 4, 4)). Placements default to the canonical
    one of each pose (``canonical``) or the photo's."""
    from .skin import skin

    W, T = avatar.kinematics.bone_poses(poses)
    if placements is None:
        placements = [canonical_placement(avatar, W[i], T[i], body) if canonical else avatar.placement
                      for i in range(len(poses))]
    out = [skin(avatar.vertices, avatar.joints, avatar.weights, skinning_matrices(avatar, W[i], placements[i]))
           for i in range(len(poses))]
    return out, list(placements), W


def rig_surface(body, params, v_cam: np.ndarray, faces: np.ndarray, scale: float, offset: np.ndarray,
                cfg: SkinConfig = SkinConfig(), refine: RefineConfig = RefineConfig(),
                cut: CutConfig = CutConfig()) -> Avatar:
    """The geometry part of rigging a result: the body's pose refitted to the camera-frame mesh
    v_cam (V, 3) / faces (F, 3), then :func:`rig_mesh` on its upright copy. No colours or
    texture yet (:func:`rig_result` adds them), so ``reconstruct`` can run it while the photo
    albedo is still being made."""
    params, refined = refine_pose(body, params, v_cam, faces, float(scale), refine)
    av = rig_mesh(v_cam @ FLIP + offset, faces, body, params, float(scale), offset, cfg, cut)
    av.stats.update(refined)
    return av


def rig_result(result_dir: str | Path, body=None, cfg: SkinConfig = SkinConfig(), textured: bool | None = None,
               refine: RefineConfig = RefineConfig(), cut: CutConfig = CutConfig(),
               rigged: Avatar | None = None) -> Avatar:
    """Rig a reconstruction folder: its textured atlas mesh (``--texture`` results; ``textured``
    None picks it when present) or its vertex-coloured surface, with the weights of its
    body.json, the body's pose first refitted to the surface (``refine``). MeshError if the
    folder is not a result or has no body.

    ``rigged``: :func:`rig_surface` already run on this folder's body and on the mesh this call
    rigs (the atlas mesh where it is textured, else the surface; by ``reconstruct``, in a worker
    thread); only the colours (or the atlas) are added."""
    from ..body.model import get_body
    from ..body.params import read_body
    from ..texture.bake import read_result_dir

    result_dir = Path(result_dir)
    record, surf = read_result_dir(result_dir)
    if not (result_dir / "body.json").exists():
        raise MeshError(f"{result_dir} has no body.json, so there is no skeleton to rig with; reconstruct with the "
                        "body-prior network (the default) or run `phorhum fit IMAGE -o` its parent folder")
    params, rec = read_body(result_dir / "body.json")
    offset = np.asarray(record.get("upright_offset", rec.get("upright_offset")), np.float64).reshape(3)
    scale = rec.get("glb_depth_scale")
    if scale is None:  # body files written before glb_depth_scale existed
        from .. import camera

        scale = camera.SUBJECT_DISTANCE / float(params.translation[2])
    atlas, png = result_dir / "mesh_textured_atlas.npz", result_dir / "mesh_textured.png"
    use_tex = (atlas.exists() and png.exists()) if textured is None else textured
    if use_tex and not (atlas.exists() and png.exists()):
        raise MeshError(f"{result_dir} has no baked texture (mesh_textured_atlas.npz + mesh_textured.png); "
                        "run `phorhum bake` on it first")
    if use_tex:
        with np.load(atlas) as z:
            v_cam, faces, uv = z["vertices"].astype(np.float64), z["faces"].astype(np.int64), z["uv"].astype(np.float64)
    else:
        v_cam, faces, uv = surf["vertices"].astype(np.float64), surf["faces"].astype(np.int64), None
    body = get_body() if body is None else body
    if rigged is not None:
        if len(rigged.source) == 0 or int(rigged.source.max()) >= len(v_cam):
            raise MeshError(f"{result_dir}: the prepared rig does not belong to this surface")
        av = rigged
    else:
        av = rig_surface(body, params, v_cam, faces, float(scale), offset, cfg, refine, cut)
    src = av.source
    if use_tex:
        uv = uv[src]
        av.uv, av.texture_png = uv, png.read_bytes()
        caps = np.unique(av.cap[av.cap >= 0])
        if len(caps):  # a cap has no atlas place: one texel of its rim, the median-coloured one
            rim_col = av.vertex_colors()  # texels at the copied uvs
            for k in caps:
                sel = np.flatnonzero(av.cap == k)
                rim = sel[np.isin(src[sel], src[av.cap < 0])] if len(sel) > 1 else sel
                col = rim_col[rim]
                pick = rim[int(np.argmin(np.abs(col - np.median(col, 0)).sum(1)))]
                uv[sel] = uv[pick]  # a texel on a chart's edge can be atlas padding (white)
    else:
        av.colors = np.clip(surf["albedo"], 0, 1)[src] if "albedo" in surf else None
    av.stats["mesh"] = "mesh_textured_atlas.npz" if use_tex else "surface.npz"
    return av

