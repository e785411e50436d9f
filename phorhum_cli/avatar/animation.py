"""``phorhum rig`` and ``phorhum animate`` in the core: avatar.glb in a result folder, and a
folder with the avatar re-posed, its clip and a strip of pictures."""
from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError, OutputError
from .pose import POSE_FORMAT, interpolate, load_pose, walk_pose
from .rig import Avatar, canonical_placement, repose, rig_result

log = logging.getLogger(__name__)

AVATAR_FILE = "avatar.glb"
ANIMATE_FILES = ("posed.glb", "pose.json", "animation.glb", "strip.png", "animate.json")


@dataclass(frozen=True)
class ClipConfig:
    """The clip of ``phorhum animate``: photo pose -> target pose, a hold, then a walk."""

    fps: float = 24.0
    """Keyframes per second (glTF interpolates between them)."""
    transition_s: float = 1.0
    """Seconds from the photo pose into the target pose."""
    hold_s: float = 0.5
    """Seconds held in the target pose."""
    walk_cycles: int = 2
    """Walk cycles (two steps each) after the hold; 0 for none."""
    cycle_s: float = 1.1
    """Seconds per walk cycle."""
    walk_speed: float = 0.55
    """Forward speed of the walk, body heights per second (the avatar moves toward +Z)."""
    strip_frames: int = 6
    """Columns of the picture strip, sampled evenly over the clip."""
    strip_size: int = 320
    """Pixels per picture."""

    def __post_init__(self) -> None:
        if not (self.fps > 0 and self.transition_s > 0 and self.hold_s >= 0 and self.cycle_s > 0):
            raise ValueError("fps, transition_s and cycle_s must be > 0 and hold_s >= 0")
        if self.walk_cycles < 0 or self.strip_frames < 1 or self.strip_size < 32:
            raise ValueError("walk_cycles must be >= 0, strip_frames >= 1, strip_size >= 32")


def _lerp_placement(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    from .gltf import matrix_to_trs, trs_to_matrix

    ta, qa, sa = matrix_to_trs(a)
    tb, qb, sb = matrix_to_trs(b)
    q = Slerp([0.0, 1.0], Rotation.from_quat([qa, qb]))([t]).as_quat()[0]
    return trs_to_matrix((1 - t) * ta + t * tb, q, (1 - t) * sa + t * sb)


def clip_frames(avatar: Avatar, body, target: dict, cfg: ClipConfig = ClipConfig()):
    """Keyframes of the clip: -> (times (T,), poses (T dicts of rotvecs), placements (T of 4x4),
    bone world poses (T, J, 4, 4), labels (T,) of 'transition' / 'hold' / 'walk')."""
    times, poses, labels, kinds = [], [], [], []
    n_tr = max(2, int(round(cfg.transition_s * cfg.fps)) + 1)
    for i in range(n_tr):
        u = i / (n_tr - 1)
        u = 0.5 - 0.5 * np.cos(np.pi * u)  # ease in and out
        times.append(i / cfg.fps)
        poses.append(interpolate(avatar.photo_pose, target, u))
        labels.append("transition")
        kinds.append(u)
    t = times[-1]
    n_hold = int(round(cfg.hold_s * cfg.fps))
    for i in range(1, n_hold + 1):
        times.append(t + i / cfg.fps)
        poses.append(target)
        labels.append("hold")
        kinds.append(1.0)
    t = times[-1]
    if cfg.walk_cycles:
        n_in = max(2, int(round(0.4 * cfg.fps)))
        start = walk_pose(0.0)
        for i in range(1, n_in + 1):
            times.append(t + i / cfg.fps)
            poses.append(interpolate(target, start, 0.5 - 0.5 * np.cos(np.pi * i / n_in)))
            labels.append("walk")
            kinds.append(1.0)
        t = times[-1]
        n_walk = int(round(cfg.walk_cycles * cfg.cycle_s * cfg.fps))
        for i in range(1, n_walk + 1):
            times.append(t + i / cfg.fps)
            poses.append(walk_pose(2 * np.pi * i / (cfg.cycle_s * cfg.fps)))
            labels.append("walk")
            kinds.append(1.0)
    W, T = avatar.kinematics.bone_poses(poses)
    height = float(np.ptp(avatar.vertices[:, 1]))
    placements, walked = [], 0.0
    t_walk0 = None
    for i, lab in enumerate(labels):
        canon = canonical_placement(avatar, W[i], T[i], body)
        if lab == "transition":
            P = _lerp_placement(avatar.placement, canon, kinds[i])
        else:
            P = canon.copy()
            if lab == "walk":
                t_walk0 = times[i] if t_walk0 is None else t_walk0
                walked = cfg.walk_speed * height * (times[i] - t_walk0)
                P[2, 3] += walked
        placements.append(P)
    return np.asarray(times), poses, placements, W, labels


def rig_result_dir(result_dir: str | Path, overwrite: bool = False, body=None,
                   rigged: Avatar | None = None) -> tuple[Path, Avatar]:
    """Write ``avatar.glb`` into a result folder (and name it in result.json): -> (path, avatar).
    ``rigged``: the surface already rigged (``rig.rig_surface``), see ``rig.rig_result``."""
    from .export import write_avatar

    result_dir = Path(result_dir)
    target = result_dir / AVATAR_FILE
    if target.exists() and not overwrite:
        raise OutputError(f"{target} already exists; pass --overwrite to replace it")
    av = rig_result(result_dir, body, rigged=rigged)
    write_avatar(av, target)
    rj = result_dir / "result.json"
    rec = json.loads(rj.read_text())
    if rec.get("files", {}).get("avatar") != AVATAR_FILE:
        rec.setdefault("files", {})["avatar"] = AVATAR_FILE
        _write_json(rj, rec)
    return target, av


def check_animate_output(out: Path, overwrite: bool) -> None:
    """OutputError if ``out`` holds anything and ``overwrite`` is off (checked before work)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a folder; choose another -o")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputError(f"{out} already exists; pass --overwrite to replace it or choose another -o")


def animate_result(result_dir: str | Path, pose: str | Path, out: str | Path, overwrite: bool = False,
                   body=None, cfg: ClipConfig = ClipConfig(), progress=None) -> dict:
    """Re-pose a result's avatar into ``pose`` (a name or a JSON file) and write ``out/``:
    posed.glb (the mesh in the target pose), pose.json, animation.glb (the skinned avatar with
    the clip), strip.png (front and side pictures along the clip) and animate.json. Returns the
    animate.json record. Nothing is written when an input is bad."""
    from PIL import Image

    from ..body.model import get_body
    from ..io.atomic import staged_dir
    from ..texture.bake import read_result_dir
    from .export import clip as make_clip
    from .export import write_avatar
    from .render import strip

    result_dir, out = Path(result_dir), Path(out)
    read_result_dir(result_dir)  # MeshError for a folder that is not a result
    if not (result_dir / "body.json").exists():
        raise MeshError(f"{result_dir} has no body.json, so there is no skeleton to animate; reconstruct with the "
                        "body-prior network (the default) or run `phorhum fit IMAGE -o` its parent folder")
    check_animate_output(out, overwrite)
    if not out.parent.is_dir():
        raise OutputError(f"{out.parent} does not exist; create it or choose another -o")
    body = get_body() if body is None else body
    from ..io.memory import resume_gc

    resume_gc()  # the start-up is over (the executable paused the collector for it)
    name, target = load_pose(pose, list(body.bone_labels))
    t0 = time.perf_counter()
    av = rig_result(result_dir, body)
    t_rig = time.perf_counter() - t0
    t1 = time.perf_counter()
    (posed,), (placement,), _ = repose(av, [target], body)
    times, poses, placements, W, labels = clip_frames(av, body, target, cfg)
    clip = make_clip(av, f"photo-to-{name}-and-walk", times, W, placements,
                     meta={"target_pose": name, "fps": cfg.fps, "segments": sorted(set(labels), key=labels.index)})
    t_clip = time.perf_counter() - t1
    t2 = time.perf_counter()
    picks = np.unique(np.linspace(0, len(times) - 1, cfg.strip_frames).round().astype(int))
    frames, _, _ = repose(av, [poses[i] for i in picks], body, [placements[i] for i in picks])
    pic = strip(frames, av.faces, av.vertex_colors(), size=cfg.strip_size, uv=av.uv, texture=av.texture())
    t_render = time.perf_counter() - t2
    record = {"format": "phorhum-animate/1", "result": str(result_dir), "pose": name, "pose_source": str(pose),
              "frames": int(len(times)), "duration_s": float(times[-1]), "strip_times_s": [float(times[i]) for i in picks],
              "rig": av.stats, "seconds": {"rig": round(t_rig, 3), "animate": round(t_clip, 3),
                                            "render": round(t_render, 3)},
              "files": {"posed": "posed.glb", "pose": "pose.json", "animation": "animation.glb", "strip": "strip.png"},
              "note": "posed.glb and animation.glb are Y-up, metres of the depth-normalised reconstruction"}
    with staged_dir(out) as tmp:
        _write_mesh(tmp / "posed.glb", av, posed)
        _write_json(tmp / "pose.json", {"format": POSE_FORMAT, "name": name, "bone_rotvecs": target,
                                         "placement": placement.tolist()})
        write_avatar(av, tmp / "animation.glb", [clip], extras={"clip_seconds": float(times[-1])})
        Image.fromarray(pic).save(tmp / "strip.png")
        _write_json(tmp / "animate.json", record)
    return record


def _write_mesh(path: Path, av: Avatar, vertices: np.ndarray) -> None:
    """A static (unskinned) GLB of the avatar's mesh at ``vertices`` with its albedo."""
    import io

    import trimesh
    from PIL import Image

    from ..io.meshes import write_mesh

    if av.uv is not None and av.texture_png is not None:
        img = Image.open(io.BytesIO(av.texture_png)).convert("RGB")
        mat = trimesh.visual.material.PBRMaterial(name="albedo", baseColorTexture=img, metallicFactor=0.0,
                                                  roughnessFactor=1.0)
        m = trimesh.Trimesh(vertices, av.faces, visual=trimesh.visual.TextureVisuals(uv=av.uv, material=mat),
                            process=False)
        path.write_bytes(m.export(file_type="glb"))
    else:
        write_mesh(path, vertices, av.faces, av.colors)


def _write_json(path: Path, rec: dict) -> None:
    from ..io.atomic import mkstemp

    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=".json", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        json.dump(rec, fh, indent=1)
    os.replace(tmp, path)
