"""One training example: subject x placement x light -> rendered buffers and point samples."""
from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phorhum_cli import camera
from phorhum_cli.errors import ConfigError
from phorhum_cli.render import sh as SH
from phorhum_cli.render.raycast import RayCaster

from .config import TEST_HDRIS, SynthConfig
from .scene import PlacedScene, place_subject
from .subject import Rig, Subject, generate_subject

log = logging.getLogger(__name__)


class Lights:
    """The environment maps (and background photos) one split may use, loaded lazily."""

    def __init__(self, cfg: SynthConfig) -> None:
        hdri_dir = Path(cfg.hdri_dir)
        if not hdri_dir.is_dir():
            raise ConfigError(f"HDRI folder {hdri_dir} does not exist: pass --hdri-dir PATH")
        paths = SH.list_envmaps(hdri_dir)
        test = [p for p in paths if p.name in TEST_HDRIS]
        train = [p for p in paths if p.name not in TEST_HDRIS]
        self.paths = test if cfg.split == "test" else train
        if cfg.split == "test" and not self.paths:  # a folder without the reserved maps
            self.paths = paths[-1:]
        if not self.paths:
            raise ConfigError(f"no .exr/.hdr environment maps for split {cfg.split} in {hdri_dir}")
        sd = Path(cfg.scenes_dir) if cfg.scenes_dir else hdri_dir.parent / "scenes"
        self.scenes = sorted(sd.glob("*.jpg")) if sd.is_dir() else []
        self._env: dict[Path, np.ndarray] = {}
        self._img: dict[Path, np.ndarray] = {}

    def env(self, p: Path) -> np.ndarray:
        if p not in self._env:
            self._env[p] = SH.load_envmap(p)
        return self._env[p]

    def scene(self, p: Path) -> np.ndarray:
        if p not in self._img:
            import cv2

            self._img[p] = cv2.imread(str(p), cv2.IMREAD_COLOR)[..., ::-1].astype(np.float32) / 255.0
        return self._img[p]


@dataclass
class Timer:
    """Seconds spent per stage (for the benchmark)."""

    t: dict = field(default_factory=dict)

    def add(self, k: str, dt: float) -> None:
        self.t[k] = self.t.get(k, 0.0) + dt


def subject_rng(cfg: SynthConfig, subject_index: int) -> np.random.Generator:
    return np.random.default_rng([cfg.split_code, cfg.seed, subject_index])


def subject_id(cfg: SynthConfig, subject_index: int) -> str:
    return f"{cfg.split}-{cfg.seed}-{subject_index:06d}"


def make_subject(cfg: SynthConfig, rig: Rig, subject_index: int) -> Subject:
    """Return subject ``subject_index`` of a dataset (deterministic)."""
    return generate_subject(subject_rng(cfg, subject_index), rig, subject_id(cfg, subject_index))


def _light(cfg: SynthConfig, lights: Lights, rng: np.random.Generator):
    path = lights.paths[int(rng.integers(len(lights.paths)))]
    env = lights.env(path)
    yaw, pitch, roll = float(rng.uniform(0, 2 * math.pi)), float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-0.1, 0.1))
    rot = SH.env_to_camera(yaw, pitch, roll)
    sh9 = SH.project_envmap(env, rot)
    # exposure: the 75th percentile of the shading over all normals lands in EXPOSURE_Q75_RANGE
    # (sunny maps then clip a little on the lit side, as photos do)
    d = np.random.default_rng(0).normal(size=(512, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    lum = SH.shading(d, sh9) @ np.array(SH.LUMA)
    q75, peak = float(np.percentile(lum, 75)), float(lum.max())
    exposure = min(float(rng.uniform(*SH.EXPOSURE_Q75_RANGE)) / max(q75, 1e-6), SH.EXPOSURE_PEAK_MAX / max(peak, 1e-6))
    return path, env, rot, sh9 * exposure, exposure, {"yaw": yaw, "pitch": pitch, "roll": roll}


def _background(cfg: SynthConfig, lights: Lights, rng: np.random.Generator, env, rot, exposure, dirs_hw):
    import cv2

    r = cfg.resolution
    if lights.scenes and rng.random() < cfg.scene_background_prob:
        p = lights.scenes[int(rng.integers(len(lights.scenes)))]
        img = lights.scene(p)
        h, w = img.shape[:2]
        side = int(min(h, w) * rng.uniform(0.5, 1.0))
        y0, x0 = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
        crop = img[y0:y0 + side, x0:x0 + side]
        if rng.random() < 0.5:
            crop = crop[:, ::-1]
        bg = cv2.resize(np.ascontiguousarray(crop), (r, r), interpolation=cv2.INTER_AREA) * rng.uniform(0.7, 1.1)
        return np.clip(bg, 0, 1), {"kind": "photo", "name": p.name, "crop": [y0, x0, side]}
    bg = SH.render_background(env, rot, dirs_hw.astype(np.float32)) * exposure
    return np.clip(bg, 0, 1), {"kind": "envmap"}


def make_example(cfg: SynthConfig, rig: Rig, lights: Lights, index: int, subject: Subject | None = None,
                 timer: Timer | None = None) -> dict:
    """Return example ``index`` as a dict of arrays in the on-disk format (see dataset.py)."""
    timer = timer or Timer()
    V = cfg.views_per_subject
    si, view = index // V, index % V
    t0 = time.perf_counter()
    if subject is None or subject.subject_id != subject_id(cfg, si):
        subject = make_subject(cfg, rig, si)
    timer.add("subject", time.perf_counter() - t0)
    rng = np.random.default_rng([cfg.split_code, cfg.seed, si, 1000 + view])
    # test views share the camera and differ only in light; train views are independent
    prng = np.random.default_rng([cfg.split_code, cfg.seed, si, 999]) if cfg.split == "test" else rng
    t0 = time.perf_counter()
    allv = np.concatenate([c.vertices[np.unique(c.faces)] for c in subject.components])
    placement = place_subject(allv, prng)
    scene = PlacedScene(subject, placement)
    timer.add("subject", time.perf_counter() - t0)

    # --- ray casting -----------------------------------------------------------------
    t0 = time.perf_counter()
    r = cfg.resolution
    dirs_hw = camera.ray_directions(r, r)
    dirs = dirs_hw.reshape(-1, 3)
    first, last = scene.caster.first_and_last_hits(dirs)
    _fill_cracks(scene, dirs, first, last, r)
    hit = first.hit
    mask = hit.reshape(r, r)
    alb_f = np.zeros((r * r, 3))
    alb_b = np.zeros((r * r, 3))
    nrm = np.zeros((r * r, 3))
    alb_f[hit] = scene.albedo(first.face[hit], first.bary[hit])
    alb_b[hit] = scene.albedo(last.face[hit], last.bary[hit])
    n = scene.normal(first.face[hit], first.bary[hit])
    facing = np.einsum("nd,nd->n", n, dirs[hit]) > 0  # front hits face the camera
    n[facing] *= -1
    nrm[hit] = n
    timer.add("raycast", time.perf_counter() - t0)

    # --- shading -----------------------------------------------------------------------
    t0 = time.perf_counter()
    hdri, env, rot, sh9, exposure, lrot = _light(cfg, lights, rng)
    shade = np.zeros((r * r, 3))
    shade[hit] = SH.shading(nrm[hit], sh9)
    bg, bg_meta = _background(cfg, lights, rng, env, rot, exposure, dirs_hw)
    img = np.where(hit[:, None], np.clip(alb_f * shade, 0, 1), bg.reshape(-1, 3))
    img = _antialias_edges(scene, img.reshape(r, r, 3), mask, bg, sh9)
    timer.add("shading", time.perf_counter() - t0)

    # --- point samples -----------------------------------------------------------------
    t0 = time.perf_counter()
    sp, sf, sb = scene.sample_visible_surface(rng, cfg.n_surface)
    s_n = scene.normal(sf, sb)
    s_a = scene.albedo(sf, sb)
    npnt, _, _ = scene.sample_visible_surface(rng, cfg.n_near)
    sig = np.asarray(cfg.near_sigmas)[rng.integers(len(cfg.near_sigmas), size=len(npnt))]
    npnt = npnt + rng.normal(size=npnt.shape) * sig[:, None]
    n_in, _, _ = scene.query(npnt)
    n_cl, n_f = scene.closest_visible(npnt)  # nearest point of the union surface
    n_a = scene.albedo(n_f, scene.barycentric(n_f, n_cl))
    lo, hi = camera.box_bounds()
    upnt = lo + rng.random((cfg.n_uniform, 3)) * (hi - lo)
    u_in, _, _ = scene.query(upnt)
    out = {}
    if cfg.store_mesh:
        keep = scene.visible_faces()
        used, inv = np.unique(scene.faces[keep], return_inverse=True)
        out["mesh_vertices"] = scene.vertices[used].astype(np.float32)
        out["mesh_faces"] = inv.reshape(-1, 3).astype(np.int32)
        out["mesh_albedo"] = _u8(scene.vertex_albedo()[used])
    timer.add("sampling", time.perf_counter() - t0)

    meta = {"index": index, "split": cfg.split, "seed": cfg.seed, "subject_index": si, "view": view,
            **subject.meta, "body": _body_record(subject.meta["body"], placement), "placement": placement.to_dict(), "hdri": hdri.name, "env_rotation": lrot,
            "env_to_camera": np.round(rot, 6).tolist(), "exposure": round(exposure, 6), "background": bg_meta,
            "components": scene.names,
            "mesh": "component faces with a vertex outside every other component, concatenated (not trimmed)"}
    out.update({
        "image": _u8(img.reshape(r, r, 3)),
        "albedo_front": _u8(alb_f.reshape(r, r, 3)),
        "albedo_back": _u8(alb_b.reshape(r, r, 3)),
        "normal_front": nrm.reshape(r, r, 3).astype(np.float16),
        "mask": mask.astype(np.uint8),
        "sh9": sh9.astype(np.float32),
        "surface_points": sp.astype(np.float32), "surface_normals": s_n.astype(np.float32),
        "surface_albedo": s_a.astype(np.float32),
        "near_points": npnt.astype(np.float32), "near_inside": n_in.astype(np.uint8), "near_albedo": n_a.astype(np.float32),
        "uniform_points": upnt.astype(np.float32), "uniform_inside": u_in.astype(np.uint8),
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    })
    return out


def _body_record(shape_pose: dict, placement) -> dict:
    """The example's true body as a ``phorhum-body/1`` record (exact floats; see body.params)."""
    from phorhum_cli.body.params import BODY_FORMAT, FRAME_NOTE

    return {"format": BODY_FORMAT, **shape_pose,
            "rotation": np.asarray(placement.rotation, float).tolist(),
            "translation": [float(x) for x in placement.translation], "frame": FRAME_NOTE,
            "anny": "anny==0.6.2, default rig and topology"}


def _fill_cracks(scene: PlacedScene, dirs: np.ndarray, first, last, r: int) -> None:
    """Re-cast, slightly jittered, the missed rays whose 4 neighbours all hit: Embree's
    intersection is not watertight, and garment layers share the body's edges, so a ray
    along an edge can slip through every layer."""
    m = first.hit.reshape(r, r)
    inner = np.zeros_like(m)
    inner[1:-1, 1:-1] = m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    idx = np.flatnonzero(inner.ravel() & ~m.ravel())
    if len(idx) == 0:
        return
    for jitter in ((0.13, 0.07), (-0.11, 0.17), (0.05, -0.19)):
        d = dirs[idx] + np.array([jitter[0], jitter[1], 0.0]) / (r * camera.FOCAL)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        sub = RayCaster.first_and_last_hits(scene.caster, d)
        ok = sub[0].hit & sub[1].hit
        for dst, src in zip((first, last), sub):
            sel = idx[ok]
            dst.hit[sel], dst.face[sel], dst.bary[sel], dst.t[sel] = True, src.face[ok], src.bary[ok], src.t[ok]
        idx = idx[~ok]
        if len(idx) == 0:
            return


def _antialias_edges(scene: PlacedScene, img: np.ndarray, mask: np.ndarray, bg: np.ndarray, sh9: np.ndarray,
                     sub: int = 3) -> np.ndarray:
    """Return the shaded image with silhouette pixels supersampled (sub x sub rays each), as
    a camera would blend person and background there. img, bg (R, R, 3); mask (R, R) bool."""
    r = mask.shape[0]
    m = np.pad(mask, 1, mode="edge")
    edge = mask != m[:-2, 1:-1]
    for sl in ((slice(2, None), slice(1, -1)), (slice(1, -1), slice(None, -2)), (slice(1, -1), slice(2, None))):
        edge |= mask != m[sl]
    ii, jj = np.nonzero(edge)
    if len(ii) == 0:
        return img
    off = (np.arange(sub) + 0.5) / sub - 0.5  # sub-pixel offsets in pixels
    oy, ox = np.meshgrid(off, off, indexing="ij")
    u = (2.0 * (jj[:, None] + 0.5 + ox.ravel()[None]) / r - 1.0).ravel()  # (E * sub^2,)
    v = (2.0 * (ii[:, None] + 0.5 + oy.ravel()[None]) / r - 1.0).ravel()
    d = np.stack([u / camera.FOCAL, v / camera.FOCAL, np.ones_like(u)], 1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = scene.caster.first_hits(np.zeros_like(d), d)
    col = np.repeat(bg[ii, jj], sub * sub, axis=0)
    if h.hit.any():
        n = scene.normal(h.face[h.hit], h.bary[h.hit])
        n[np.einsum("nd,nd->n", n, d[h.hit]) > 0] *= -1
        col[h.hit] = np.clip(scene.albedo(h.face[h.hit], h.bary[h.hit]) * SH.shading(n, sh9), 0, 1)
    out = img.copy()
    out[ii, jj] = col.reshape(len(ii), sub * sub, 3).mean(1)
    return out


def _u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.round(x * 255.0), 0, 255).astype(np.uint8)
