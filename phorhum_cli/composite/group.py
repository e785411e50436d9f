"""Group pictures (paper fig. 9): re-shade subjects with a scene's light, stand them on one
ground plane, render them under one camera and composite them onto the scene photo.

World frame = the composite camera's frame, with phorhum's conventions (x right, y down,
z forward, camera at the origin looking horizontally). The ground is the plane y = ``ground``
(metres below the camera). A subject's local frame has its feet centre at the origin.
"""
from __future__ import annotations

import json
import logging
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .. import camera
from ..errors import ConfigError, InputImageError, MeshError
from ..io.atomic import mkdtemp
from ..io.jsonfile import read_json

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]

MIN_SCENE_SIDE = 64
"""Scene photos smaller than this on either side are refused."""
FEET_V = 0.85
"""Automatic layout: feet at this vertical NDC position (1 = bottom edge)."""
HEIGHT_NDC = 1.1
"""Automatic layout: the tallest subject spans this much of the NDC height (2 = whole image)."""
GAP = 0.25
"""Automatic layout: metres between neighbours' bounding boxes."""


@dataclass
class Subject:
    """One reconstructed person, in its own local frame (feet centre at the origin, y down)."""

    name: str
    vertices: np.ndarray
    """(V, 3) float64 local coordinates."""
    faces: np.ndarray
    albedo: np.ndarray
    normals: np.ndarray
    source: Path
    checkpoint: str | None = None

    @property
    def size(self) -> np.ndarray:
        """(3,) extent (width, height, depth) in metres."""
        return self.vertices.max(0) - self.vertices.min(0)


@dataclass
class Placement:
    """Where a subject stands: ground position (x, z), yaw (degrees about the vertical), scale."""

    x: float = 0.0
    z: float = camera.SUBJECT_DISTANCE
    yaw: float = 0.0
    scale: float = 1.0


@dataclass
class GroupLayout:
    """Camera and placements of a group picture."""

    focal_ndc: float
    """Vertical focal length in NDC (image half-height = 1)."""
    ground: float
    """Ground plane y (metres below the camera)."""
    placements: list[Placement] = field(default_factory=list)


def load_subject(result_dir: Path, albedo: str | None = None) -> Subject:
    """Read a result directory into a Subject; MeshError if it holds no usable mesh.

    ``albedo``: ``photo`` or ``network`` per-vertex albedo (None: result.json's ``albedo``,
    ``network`` for results older than the photo albedo)."""
    from ..texture.bake import read_result_dir
    from ..texture.photo_albedo import check_source, surface_albedo

    result_dir = Path(result_dir)
    if not result_dir.is_dir():
        raise MeshError(f"subject {result_dir} is not a directory; pass result directories of "
                        "`phorhum reconstruct` or photos")
    record, surf = read_result_dir(result_dir)
    if "albedo" in surf:
        surf["albedo"] = surface_albedo(surf, check_source(albedo or record.get("albedo", "network")),
                                        f"{result_dir}/surface.npz")
    for k in ("albedo", "normals"):
        if k not in surf or len(surf[k]) != len(surf["vertices"]):
            raise MeshError(f"{result_dir}/surface.npz has no per-vertex {k}; re-run `phorhum reconstruct`")
    v = surf["vertices"].astype(np.float64)
    lo, hi = v.min(0), v.max(0)
    feet = np.array([(lo[0] + hi[0]) / 2, hi[1], (lo[2] + hi[2]) / 2])  # y down: feet at max y
    return Subject(name=result_dir.name, vertices=v - feet, faces=surf["faces"].astype(np.int64),
                   albedo=surf["albedo"].astype(np.float32), normals=surf["normals"].astype(np.float32),
                   source=result_dir, checkpoint=record.get("checkpoint"))


def auto_layout(subjects: list[Subject], width: int, height: int, focal_ndc: float = camera.FOCAL) -> GroupLayout:
    """Side by side, facing the camera, centred, feet at FEET_V, the tallest filling HEIGHT_NDC."""
    sizes = np.array([s.size for s in subjects])  # (n, 3)
    tall = float(sizes[:, 1].max())
    z = focal_ndc * tall / HEIGHT_NDC
    total = float(sizes[:, 0].sum() + GAP * (len(subjects) - 1))
    aspect = width / height
    # Horizontal NDC of the vertical focal: u = focal * x / z / aspect; keep |u| <= 0.9.
    z = max(z, focal_ndc * (total / 2) / (0.9 * aspect))
    ground = FEET_V * z / focal_ndc
    xs, x = [], -total / 2
    for w in sizes[:, 0]:
        xs.append(x + w / 2)
        x += w + GAP
    return GroupLayout(focal_ndc=focal_ndc, ground=ground,
                       placements=[Placement(x=float(xi), z=float(z)) for xi in xs])


def parse_layout(path: Path, subjects: list[Subject], base: GroupLayout) -> GroupLayout:
    """Apply a layout JSON on top of ``base``; ConfigError if it does not parse or is wrong.

    Format: ``{"subjects": {NAME: {"x": m, "z": m, "yaw": deg, "scale": s}, ...},
    "ground": m below the camera (optional), "focal": NDC (optional)}``; ``subjects`` may also be
    a list of such objects with a ``name`` key (NAME = the result folder's name, or its index).
    Subjects not named keep their automatic place.
    """
    path = Path(path)
    raw = read_json(path, ConfigError, "layout", "pass a JSON file (see `phorhum composite --help`)")
    if not isinstance(raw, dict):
        raise ConfigError(f"layout {path} must be a JSON object with a 'subjects' entry")
    unknown_keys = set(raw) - {"subjects", "ground", "focal"}
    if unknown_keys:
        raise ConfigError(f"layout {path} has unknown keys {sorted(unknown_keys)}; use subjects, ground, focal")
    entries = raw.get("subjects", {})
    if isinstance(entries, list):
        items = []
        for e in entries:
            if not isinstance(e, dict) or "name" not in e:
                raise ConfigError(f"layout {path}: every entry of the 'subjects' list needs a 'name'")
            items.append((str(e["name"]), {k: v for k, v in e.items() if k != "name"}))
    elif isinstance(entries, dict):
        items = [(str(k), v) for k, v in entries.items()]
    else:
        raise ConfigError(f"layout {path}: 'subjects' must be an object or a list")
    names = {s.name: i for i, s in enumerate(subjects)}
    out = GroupLayout(base.focal_ndc, base.ground, [Placement(**vars(p)) for p in base.placements])

    def num(v, what):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"layout {path}: {what} must be a finite number, got {v!r}")
        return float(v)

    for name, spec in items:
        idx = names.get(name)
        if idx is None and name.isdigit() and int(name) < len(subjects):
            idx = int(name)
        if idx is None:
            raise ConfigError(f"layout {path} names unknown subject {name!r}; subjects are "
                              f"{', '.join(sorted(names)) or '(none)'}")
        if not isinstance(spec, dict):
            raise ConfigError(f"layout {path}: subject {name!r} must map to an object of x, z, yaw, scale")
        bad = set(spec) - {"x", "z", "yaw", "scale"}
        if bad:
            raise ConfigError(f"layout {path}: subject {name!r} has unknown keys {sorted(bad)}; use x, z, yaw, scale")
        p = out.placements[idx]
        for k, v in spec.items():
            setattr(p, k, num(v, f"{name}.{k}"))
        if p.scale <= 0 or p.z <= 0.1:
            raise ConfigError(f"layout {path}: subject {name!r} needs scale > 0 and z > 0.1 m (in front of the camera)")
    if "ground" in raw:
        out.ground = num(raw["ground"], "ground")
    if "focal" in raw:
        out.focal_ndc = num(raw["focal"], "focal")
        if out.focal_ndc <= 0.1:
            raise ConfigError(f"layout {path}: focal must be > 0.1 (NDC units)")
    return out


def place(subject: Subject, p: Placement, ground: float) -> tuple[np.ndarray, np.ndarray]:
    """World (camera-frame) vertices (V, 3) and normals (V, 3) of a placed subject."""
    from ..light.code import rotate_about_vertical

    v = rotate_about_vertical(subject.vertices * p.scale, p.yaw, np.zeros(3)).astype(np.float64)
    n = rotate_about_vertical(subject.normals, p.yaw, np.zeros(3))
    return v + np.array([p.x, ground, p.z]), n


def contact_shadows(subjects: list[Subject], layout: GroupLayout, width: int, height: int,
                    strength: float = 0.55) -> np.ndarray:
    """Soft elliptical contact shadows on the ground plane: (H, W) float32 in [0, strength]."""
    from ..render.gl import Pinhole

    cam = Pinhole(width, height, layout.focal_ndc * height / 2.0)
    d = cam.rays()  # (H, W, 3), z = 1
    hits = d[..., 1] > 1e-6  # rays below the horizon meet the ground y = ground
    t = np.where(hits, layout.ground / np.where(hits, d[..., 1], 1.0), 0.0)
    X, Z = d[..., 0] * t, t
    keep = np.ones((height, width), np.float64)
    for s, p in zip(subjects, layout.placements):
        w, _, dep = s.size * p.scale
        a, b = 0.45 * w + 0.05, 0.5 * dep + 0.08
        dx, dz = X - p.x, Z - p.z
        c, si = math.cos(math.radians(p.yaw)), math.sin(math.radians(p.yaw))
        lx, lz = c * dx - si * dz, si * dx + c * dz
        r2 = (lx / a) ** 2 + (lz / b) ** 2
        keep *= 1.0 - np.where(hits, np.exp(-1.5 * np.minimum(r2, 50.0)), 0.0)
    return (strength * (1.0 - keep)).astype(np.float32)


@dataclass
class GroupPicture:
    """What a composite produces (in memory)."""

    image: np.ndarray
    """(H, W, 3) float32 the group picture."""
    layers: list
    """Per subject (H, W, 4) float32 RGBA: its visible pixels."""
    shadow: np.ndarray
    """(H, W) float32 darkening applied to the scene."""
    layout: GroupLayout
    meshes: list
    """Per subject (vertices, faces, shaded colours) in the world frame."""
    greyscale: bool = False
    """The subjects were rendered in greys (a black-and-white scene, :func:`compose`)."""


def compose(scene_rgb: np.ndarray, subjects: list[Subject], model, code: np.ndarray,
            layout: GroupLayout | None = None, device="cpu", backend: str = "auto",
            gain: float = 1.0, greyscale: bool | None = None) -> GroupPicture:
    """Re-shade every subject with ``code`` (its shading times ``gain``, the light's exposure),
    place, render and alpha-over onto the scene.

    ``greyscale``: render the subjects in greys (their shaded colours' luminance), as they
    would appear in a black-and-white photo; None: when the scene itself is greyscale
    (``texture.photo_albedo.is_greyscale``), so people composited into a black-and-white
    photo are black and white too."""
    from ..light.relight import relight_colours
    from ..render.gl import Pinhole, render_layers
    from ..texture.photo_albedo import is_greyscale, neutral

    H, W = scene_rgb.shape[:2]
    if min(H, W) < MIN_SCENE_SIDE:
        raise InputImageError(f"scene is only {W}x{H} pixels; a group picture needs at least "
                              f"{MIN_SCENE_SIDE}x{MIN_SCENE_SIDE}")
    if not subjects:
        raise ConfigError("composite needs at least one subject")
    layout = layout or auto_layout(subjects, W, H)
    if greyscale is None:
        greyscale = is_greyscale(scene_rgb.astype(np.float32) / 255.0, None)
    meshes = []
    for s, p in zip(subjects, layout.placements):
        v, n = place(s, p, layout.ground)
        _, shaded = relight_colours(model, s.albedo, n, code, device, gain)
        meshes.append((v, s.faces, neutral(shaded) if greyscale else shaded))
    cam = Pinhole(W, H, layout.focal_ndc * H / 2.0)
    lay = render_layers(meshes, cam, backend=backend)
    shadow = contact_shadows(subjects, layout, W, H)
    base = scene_rgb.astype(np.float32) / 255.0 * (1.0 - shadow[..., None])
    alpha = (lay.ids >= 0).astype(np.float32)[..., None]
    image = base * (1.0 - alpha) + lay.color * alpha
    layers = []
    for k in range(len(subjects)):
        a = (lay.ids == k).astype(np.float32)[..., None]
        layers.append(np.concatenate([lay.layer_colors[k] * a, a], -1))
    return GroupPicture(image=image, layers=layers, shadow=shadow, layout=layout, meshes=meshes,
                        greyscale=bool(greyscale))


def scene_glb(pic: GroupPicture, names: list[str]) -> bytes:
    """The placed, re-shaded subjects and a ground disk as one Y-up glTF binary."""
    import trimesh

    flip = np.array([1.0, -1.0, -1.0])  # camera frame -> Y-up (180 degrees about x)
    scene = trimesh.Scene()
    for (v, f, c), name in zip(pic.meshes, names):
        m = trimesh.Trimesh(v * flip, f, process=False)
        rgba = np.concatenate([(np.clip(c, 0, 1) * 255 + 0.5).astype(np.uint8),
                               np.full((len(c), 1), 255, np.uint8)], 1)
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=rgba)
        scene.add_geometry(m, geom_name=name)
    zs = [p.z for p in pic.layout.placements]
    disk = trimesh.creation.cylinder(radius=max(2.0, max(zs)), height=0.01, sections=64)
    disk.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    disk.apply_translation([0.0, -pic.layout.ground - 0.005, -float(np.mean(zs))])
    disk.visual = trimesh.visual.ColorVisuals(disk, vertex_colors=np.tile([180, 180, 180, 255], (len(disk.vertices), 1)))
    scene.add_geometry(disk, geom_name="ground")
    return scene.export(file_type="glb")


def write_group(pic: GroupPicture, out_png: Path, names: list[str], extra: dict | None = None) -> dict[str, Path]:
    """Write OUT.png, OUT_layer{i}_{name}.png (RGBA), OUT_shadow.png, OUT.glb, OUT.json.

    Everything goes to a temporary folder beside OUT first and is renamed into place at the end.
    """
    from ..io.images import save_png

    out_png = Path(out_png)
    stem, parent = out_png.stem, out_png.parent
    tmp = Path(mkdtemp(prefix=f".{stem}.", dir=parent))
    try:
        files = {"image": f"{stem}.png"}
        save_png(tmp / files["image"], pic.image)
        for i, (layer, name) in enumerate(zip(pic.layers, names)):
            safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
            key = f"layer{i}"
            files[key] = f"{stem}_layer{i}_{safe}.png"
            save_png(tmp / files[key], layer)
        sh = np.concatenate([np.zeros(pic.shadow.shape + (3,), np.float32), pic.shadow[..., None]], -1)
        files["shadow"] = f"{stem}_shadow.png"
        save_png(tmp / files["shadow"], sh)
        files["scene"] = f"{stem}.glb"
        (tmp / files["scene"]).write_bytes(scene_glb(pic, names))
        files["record"] = f"{stem}.json"
        lay = pic.layout
        rec = {"format": "phorhum-group/1", "focal_ndc": lay.focal_ndc, "ground": lay.ground,
               "subjects": {n: vars(p) for n, p in zip(names, lay.placements)}, "files": files,
               **(extra or {})}
        (tmp / files["record"]).write_text(json.dumps(rec, indent=1))
        paths = {}
        for k, name in files.items():
            os.replace(tmp / name, parent / name)
            paths[k] = parent / name
        return paths
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
