"""Re-shade a reconstruction under another illumination code (paper fig. 9): a' = a * s(n, l').

The shading network s of the checkpoint is evaluated per vertex (and per texel when a baked
atlas exists); albedo and geometry stay as reconstructed.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import LightError, OutputError
from ..io.atomic import staged_dir

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]


def shade_normals(model, normals: np.ndarray, code: np.ndarray, device="cpu", batch: int = 262144) -> np.ndarray:
    """Return s(n, l): normals (N, 3), code (L,) -> shading (N, 3) float32 >= 0."""
    import torch

    code = np.asarray(code, np.float32).ravel()
    if code.size != model.cfg.illum_dim:
        raise LightError(f"illumination code has {code.size} values but the network expects "
                         f"{model.cfg.illum_dim}; use a light file written with the same checkpoint")
    n = np.asarray(normals, np.float32)
    out = np.empty((len(n), 3), np.float32)
    l = torch.from_numpy(code).to(device)[None]  # (1, L)
    with torch.no_grad():
        for i in range(0, len(n), batch):
            nn_ = torch.from_numpy(n[i:i + batch]).to(device)[None]  # (1, n, 3)
            out[i:i + batch] = model.shade(nn_, l)[0].float().cpu().numpy()
    return out


def relight_colours(model, albedo: np.ndarray, normals: np.ndarray, code: np.ndarray,
                    device="cpu", gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Return (shading (N, 3), shaded = clip(albedo * shading) (N, 3)) under ``code``, the
    shading multiplied by ``gain`` (the light's exposure, :func:`~.code.exposure_gain`)."""
    s = shade_normals(model, normals, code, device)
    if gain != 1.0:
        s *= np.float32(gain)
    return s, np.clip(np.asarray(albedo, np.float32) * s, 0.0, 1.0)


def turntable(model, vertices: np.ndarray, faces: np.ndarray, albedo: np.ndarray, normals: np.ndarray,
              code: np.ndarray, frames: int = 8, size: int = 256, device="cpu",
              gain: float = 1.0) -> list[np.ndarray]:
    """Renders of the subject turning in place under a light fixed to the camera: frames x (S, S, 3)."""
    from ..render.mesh_render import render_mesh
    from .code import rotate_about_vertical

    v = np.asarray(vertices, np.float64)
    c = (v.min(0) + v.max(0)) / 2.0
    out = []
    for k in range(frames):
        ang = 360.0 * k / frames
        rv = rotate_about_vertical(v, ang, c)
        rn = rotate_about_vertical(normals, ang, np.zeros(3))
        _, col = relight_colours(model, albedo, rn, code, device, gain)
        img, mask = render_mesh(rv, faces, col, size, size)
        img[~mask] = 1.0
        out.append(img)
    return out


def relight_atlas(model, atlas_npz: Path, texture_png: Path, code: np.ndarray, device="cpu",
                  query_size: int = 1024, gain: float = 1.0) -> np.ndarray:
    """Per-texel relit atlas: albedo texel * gain * s(n_texel, l) -> (S, S, 3) float32."""
    import cv2

    from ..io.images import load_image
    from ..texture.atlas import dilate, rasterize_uv

    with np.load(atlas_npz) as z:
        uv, faces, normals = z["uv"].astype(np.float64), z["faces"].astype(np.int64), z["normals"]
    alb = load_image(texture_png).astype(np.float32) / 255.0
    S = alb.shape[0]
    if len(normals) != len(uv):
        raise OutputError(f"{atlas_npz} has no normals; re-run `phorhum bake`")
    qs = min(S, query_size)
    face_id, bary = rasterize_uv(uv, faces, qs)
    cov = face_id >= 0
    n = (normals[faces[face_id[cov]]] * bary[cov][:, :, None]).sum(1)  # (K, 3)
    s = np.zeros((qs, qs, 3), np.float32)
    s[cov] = shade_normals(model, n, code, device) * np.float32(gain)
    s = dilate(s, cov, passes=max(8, 2 * qs // 256))
    if qs < S:
        s = cv2.resize(s, (S, S), interpolation=cv2.INTER_LINEAR)
    return np.clip(alb * s, 0.0, 1.0)


def relight_result_dir(result_dir: str | Path, code: np.ndarray, out_dir: str | Path, model,
                       device="cpu", frames: int = 8, size: int = 384, light_source: str | None = None,
                       overwrite: bool = False, progress: ProgressFn | None = None,
                       albedo: str | None = None, exposure: float | None = None,
                       light_from: str | None = None) -> dict[str, Path]:
    """Relight a reconstruction folder under ``code``; write into ``out_dir``; return name -> path.

    ``exposure``: the factor on the light's shading; None: :func:`~.code.exposure_gain` (1 for
    a light within the training data's exposure range, less for a brighter one). relight.json
    records it, and ``light_from`` (where in the source photo the light was read: ``person`` or
    ``scene``; None for a light file).

    ``albedo``: the per-vertex source relit, ``photo`` or ``network`` (None: result.json's
    ``albedo``, ``network`` for older results); a baked atlas is relit as it was baked.

    Files: mesh_relit.glb (vertex colours, Y-up like mesh_shaded.glb), relit_front.png,
    relit_back.png, relit_turntable.png (``frames`` views), light.json, and, when the folder
    has a baked atlas, mesh_relit_textured.glb + .obj/.mtl/.png.
    """
    from ..io.images import save_png
    from ..io.meshes import write_mesh
    from ..render.mesh_render import render_mesh, turn_around
    from ..texture.bake import upright_transform, read_result_dir
    from .code import resolve_exposure, save_fitted_light

    cb = progress or (lambda *a: None)
    result_dir, out_dir = Path(result_dir), Path(out_dir)
    record, surf = read_result_dir(result_dir)
    if "albedo" not in surf or "normals" not in surf:
        raise OutputError(f"{result_dir}/surface.npz lacks albedo or normals; re-run `phorhum reconstruct`")
    from ..texture.photo_albedo import check_source, surface_albedo

    albedo = check_source(albedo or record.get("albedo", "network"))
    surf["albedo"] = surface_albedo(surf, albedo, f"{result_dir}/surface.npz")
    if out_dir.exists() and not overwrite:
        raise OutputError(f"{out_dir} already exists; pass --overwrite or choose another -o")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    gain, exposure_record = resolve_exposure(model, code, exposure, device)
    v, f = surf["vertices"], surf["faces"].astype(np.int64)
    shading, shaded = relight_colours(model, surf["albedo"], surf["normals"], code, device, gain)
    with staged_dir(out_dir) as tmp:
        names = {}
        off = record.get("upright_offset")
        tf = upright_transform(off if off is not None else [0.0, 0.0, 0.0])
        write_mesh(tmp / "mesh_relit.glb", tf(v), f, shaded)
        names["mesh_relit"] = "mesh_relit.glb"
        np.savez(tmp / "relit.npz", shading=shading, shaded=shaded, code=np.asarray(code, np.float32))
        names["relit"] = "relit.npz"
        cb("render", 0, frames + 2)
        img, mask = render_mesh(v, f, shaded, size, size)
        img[~mask] = 1.0
        save_png(tmp / "relit_front.png", img)
        back_n = surf["normals"] * np.array([-1.0, 1.0, -1.0], np.float32)
        _, back_col = relight_colours(model, surf["albedo"], back_n, code, device, gain)
        img, mask = render_mesh(turn_around(v), f, back_col, size, size)
        img[~mask] = 1.0
        save_png(tmp / "relit_back.png", img)
        names.update(front="relit_front.png", back="relit_back.png")
        cb("render", 2, frames + 2)
        views = turntable(model, v, f, surf["albedo"], surf["normals"], code, frames, size // 2, device, gain)
        save_png(tmp / "relit_turntable.png", np.concatenate(views, axis=1))
        names["turntable"] = "relit_turntable.png"
        cb("render", frames + 2, frames + 2)
        save_fitted_light(tmp / "light.json", model, code, device, source=light_source,
                          checkpoint=record.get("checkpoint"), gain=gain)
        names["light"] = "light.json"
        atlas, tex = result_dir / "mesh_textured_atlas.npz", result_dir / "mesh_textured.png"
        if atlas.exists() and tex.exists():
            from ..texture.bake import BakedMesh, write_textured

            relit_tex = relight_atlas(model, atlas, tex, code, device, gain=gain)
            with np.load(atlas) as z:
                baked = BakedMesh(vertices=z["vertices"].astype(np.float64), faces=z["faces"].astype(np.int64),
                                  uv=z["uv"].astype(np.float64), texture=relit_tex)
            for k, p in write_textured(baked, tmp, "mesh_relit_textured", transform=tf).items():
                if k != "atlas":
                    names[f"textured_{k}"] = p.name
                else:
                    p.unlink()
        (tmp / "relight.json").write_text(json.dumps({"format": "phorhum-relight/1", "result": str(result_dir),
                                                      "light_source": light_source, "light_from": light_from,
                                                      "albedo": albedo,
                                                      "exposure": exposure_record,
                                                      "atlas_albedo": record.get("atlas_albedo", "network") if "textured_glb" in names else None,
                                                      "files": names}, indent=1))
        names["record"] = "relight.json"
    return {k: out_dir / n for k, n in names.items()}
