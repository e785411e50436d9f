"""Bake the albedo field into a UV texture atlas (glTF PBR baseColorTexture, OBJ + MTL + PNG).

Per texel the 3D surface point is found by rasterising the charts in UV space and is sent to
the network's albedo head (paper §3.1: albedo is a field, so it can be queried anywhere on the
surface, finer than the vertices). A bare mesh without a network falls back to its
interpolated vertex colours.
"""
from __future__ import annotations

import json
import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError, MeshError
from ..io.atomic import mkdtemp
from .atlas import dilate, quadric_decimate, rasterize_uv, rasterize_uv_conservative, unwrap

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]
AlbedoFn = Callable[[np.ndarray], np.ndarray]
"""(N, 3) camera-frame points -> (N, 3) albedo in [0, 1]."""

MAX_FACES = 10_000
"""Meshes above this are decimated (quadric) before unwrapping: xatlas grows faster than the
face count here (5k faces 1.0 s, 10k 1.8 s, 20k 7.6 s, 40k 15.9 s on a busy 2-core machine),
and 10k quadric faces keep the 92k-face reconstruction within 0.4 mm on average."""
QUERY_SIZE = 512
"""Texels are queried on at most this grid and upsampled: the albedo field carries no detail
finer than the 128-pixel input (~15 mm a pixel on a person); 512^2 samples the surface every
~3 mm (about 130k queries for a person) where 1024^2 cost 4x the queries, and renders of
either atlas differ from the vertex albedo by about 0.1 of 255 on average (README, speed)."""


@dataclass
class BakedMesh:
    """A UV-mapped mesh and its albedo atlas."""

    vertices: np.ndarray
    """(W, 3) float64: atlas vertices (seams split vertices), same frame as the input mesh."""
    faces: np.ndarray
    """(F, 3) int64 into ``vertices``."""
    uv: np.ndarray
    """(W, 2) float64 in [0, 1], v up."""
    texture: np.ndarray
    """(S, S, 3) float32 in [0, 1], row 0 = top (v = 1)."""
    normals: np.ndarray | None = None
    """(W, 3) float32 unit vertex normals (for per-texel relighting), or None."""
    covered: np.ndarray | None = None
    """(S, S) bool: texels inside a chart, found on the query grid (nearest-upsampled to S)."""
    timings: dict | None = None


@dataclass
class AtlasLayout:
    """The geometry half of a bake, which needs no colour: the decimated mesh, its unwrap and the
    texel points of the query grid. ``reconstruct --texture`` makes it on the second core while
    the colour pass and the photo albedo run (:func:`decimate_for_atlas`, :func:`layout_atlas`)."""

    n_vertices: int
    """V and F of the input mesh, and the size, query grid and face budget it was made for."""
    n_faces: int
    size: int
    query_size: int
    max_faces: int
    vertices: np.ndarray
    """(V', 3) float64 decimated vertices."""
    faces: np.ndarray
    """(F', 3) int64."""
    nearest: np.ndarray | None
    """(V',) int64: the input vertex whose values each decimated vertex takes (quadric
    decimation's transfer); None where the vertex-clustering fallback averaged them instead."""
    vmap: np.ndarray | None = None
    """(W,) atlas vertex -> decimated vertex; with ``atlas_faces`` (F', 3) and ``uv`` (W, 2)."""
    atlas_faces: np.ndarray | None = None
    uv: np.ndarray | None = None
    face_id: np.ndarray | None = None
    """(Q, Q) face of each query texel (-1 outside every chart) and its barycentrics (Q, Q, 3)."""
    bary: np.ndarray | None = None
    decimate_s: float = 0.0
    unwrap_s: float = 0.0
    raster_s: float = 0.0

    def fits(self, vertices: np.ndarray, faces: np.ndarray, size: int, query_size: int, max_faces: int) -> bool:
        """Whether this layout was made for this mesh (by its counts) and these settings."""
        return (self.n_vertices, self.n_faces, self.size, self.query_size, self.max_faces) == (
            len(vertices), len(faces), size, min(size, query_size), max_faces) and self.face_id is not None


def decimate_for_atlas(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MAX_FACES) -> AtlasLayout:
    """The decimation step of :func:`bake_albedo` alone: vertices (V, 3), faces (F, 3) -> an
    AtlasLayout without its unwrap (:func:`layout_atlas` adds it). Values (albedo, normals) are
    transferred later through ``nearest``, as :func:`~.atlas.quadric_decimate` transfers them."""
    t0 = time.perf_counter()
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    index = np.arange(len(v), dtype=np.float64)[:, None]
    dv, df, idx = quadric_decimate(v, f, max_faces, index)  # the index rides along as a value
    nearest = None if idx is None else np.rint(idx[:, 0]).astype(np.int64)
    if idx is not None and not np.allclose(idx[:, 0], nearest):  # averaged: the clustering fallback
        nearest = None
    return AtlasLayout(n_vertices=len(v), n_faces=len(f), size=0, query_size=0, max_faces=max_faces,
                       vertices=dv, faces=df, nearest=nearest, decimate_s=time.perf_counter() - t0)


def layout_atlas(layout: AtlasLayout, size: int = 2048, query_size: int = QUERY_SIZE) -> AtlasLayout:
    """Unwrap a decimated AtlasLayout for a ``size``² atlas and rasterise its ``query_size``²
    query grid (in place; returned)."""
    t1 = time.perf_counter()
    qs = min(size, query_size)
    vmap, af, uv = unwrap(layout.vertices, layout.faces, size, padding=max(4, 4 * size // qs))
    t2 = time.perf_counter()
    # on a query grid coarser than the atlas, charts narrower than a query texel must still get
    # their own colour: every texel a face touches is sampled (on that face)
    face_id, bary = (rasterize_uv_conservative if qs < size else rasterize_uv)(uv, af, qs)
    layout.size, layout.query_size = size, qs
    layout.vmap, layout.atlas_faces, layout.uv, layout.face_id, layout.bary = vmap, af, uv, face_id, bary
    layout.unwrap_s, layout.raster_s = t2 - t1, time.perf_counter() - t2
    return layout


def bake_albedo(vertices: np.ndarray, faces: np.ndarray, size: int = 2048,
                albedo_fn: AlbedoFn | None = None, vertex_albedo: np.ndarray | None = None,
                normals: np.ndarray | None = None, max_faces: int = MAX_FACES,
                query_size: int = QUERY_SIZE, progress: ProgressFn | None = None,
                layout: AtlasLayout | None = None) -> BakedMesh:
    """Unwrap and bake: -> BakedMesh.

    vertices (V, 3), faces (F, 3); ``albedo_fn`` queried at texel points, else
    ``vertex_albedo`` (V, 3) is interpolated. ``normals`` (V, 3) ride along (taken from the
    nearest input vertex by the decimation) for per-texel relighting. ``layout``: the geometry
    half already made for this mesh and these settings (:func:`layout_atlas`); ignored, and made
    afresh, when it does not fit them.
    """
    if size < 64 or size > 8192 or size & (size - 1):
        raise ConfigError(f"texture size {size} must be a power of two between 64 and 8192")
    if albedo_fn is None and vertex_albedo is None:
        raise ConfigError("bake needs an albedo source: a network (result directory) or vertex colours")
    if len(faces) == 0:
        raise MeshError("the mesh has no faces; nothing to bake")
    cb = progress or (lambda *a: None)
    qs = min(size, query_size)
    extra = [a for a in (vertex_albedo, normals) if a is not None]
    vals = np.concatenate([np.asarray(a, np.float64) for a in extra], 1) if extra else None
    if layout is None or not layout.fits(vertices, faces, size, query_size, max_faces):
        cb("unwrap", 0, 1)
        layout = layout_atlas(decimate_for_atlas(vertices, faces, max_faces), size, query_size)
        cb("unwrap", 1, 1)
    t0 = time.perf_counter()
    v, f = layout.vertices, layout.faces
    if vals is not None:
        if layout.nearest is not None:
            vals = vals[layout.nearest]
        else:  # the clustering fallback: its own per-cluster averages
            vals = quadric_decimate(vertices, faces, max_faces, vals)[2]
    va, nrm = None, None
    if vals is not None:
        k = 0
        if vertex_albedo is not None:
            va, k = vals[:, :3], 3
        if normals is not None:
            nrm = vals[:, k:k + 3]
            nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-8)
    vmap, af, uv, face_id, bary = layout.vmap, layout.atlas_faces, layout.uv, layout.face_id, layout.bary
    av = v[vmap]  # (W, 3)
    cov = face_id >= 0
    fid = face_id[cov]
    w = bary[cov].astype(np.float64)[:, :, None]  # (K, 3, 1)
    pts = (av[af[fid]] * w).sum(1)  # (K, 3)
    t3 = time.perf_counter()
    if albedo_fn is not None:
        col = np.empty((len(pts), 3), np.float32)
        step = 131072
        for i in range(0, len(pts), step):
            col[i:i + step] = albedo_fn(pts[i:i + step])
            cb("bake albedo", min(i + step, len(pts)), len(pts))
    else:
        col = (va[vmap][af[fid]] * w).sum(1).astype(np.float32)
    t4 = time.perf_counter()
    tex = np.zeros((qs, qs, 3), np.float32)
    tex[cov] = np.clip(col, 0.0, 1.0)
    tex = dilate(tex, cov, passes=max(8, 2 * qs // 256))
    if qs < size:
        import cv2

        tex = cv2.resize(tex, (size, size), interpolation=cv2.INTER_LINEAR)
        # not rasterize_uv at the full size: 1.8 s of CPU for 2048^2, for a mask nothing reads
        # closer than the query grid's texel
        cov_full = cv2.resize(cov.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST) > 0
    else:
        cov_full = cov
    t5 = time.perf_counter()
    timings = {"decimate_s": layout.decimate_s, "unwrap_s": layout.unwrap_s, "raster_s": layout.raster_s,
               "transfer_s": t3 - t0, "query_s": t4 - t3,
               "dilate_s": t5 - t4, "faces_in": int(len(faces)), "faces_out": int(len(f)),
               "texels_queried": int(len(pts))}
    log.info("bake: %s", timings)
    return BakedMesh(vertices=av, faces=af, uv=uv, texture=np.clip(tex, 0, 1),
                     normals=None if nrm is None else nrm[vmap].astype(np.float32),
                     covered=cov_full, timings=timings)


def to_textured_trimesh(baked: BakedMesh, texture: np.ndarray | None = None, transform=None):
    """A trimesh.Trimesh with TextureVisuals + PBRMaterial; ``transform`` maps vertices (V, 3)."""
    import trimesh
    from PIL import Image

    tex = baked.texture if texture is None else texture
    img = Image.fromarray((np.clip(tex, 0, 1) * 255 + 0.5).astype(np.uint8))
    mat = trimesh.visual.material.PBRMaterial(name="albedo", baseColorTexture=img, metallicFactor=0.0,
                                              roughnessFactor=1.0)
    v = baked.vertices if transform is None else transform(baked.vertices)
    return trimesh.Trimesh(v, baked.faces, visual=trimesh.visual.TextureVisuals(uv=baked.uv, material=mat),
                           process=False)


def textured_files(out_dir: Path, stem: str = "mesh_textured") -> list[Path]:
    """The files :func:`write_textured` writes for ``stem`` in ``out_dir``."""
    out_dir = Path(out_dir)
    return [out_dir / f"{stem}{ext}" for ext in (".glb", ".obj", ".mtl", ".png", "_atlas.npz")]


def write_textured(baked: BakedMesh, out_dir: Path, stem: str = "mesh_textured",
                   texture: np.ndarray | None = None, transform=None) -> dict[str, Path]:
    """Write ``stem.glb`` and ``stem.obj`` + ``stem.mtl`` + ``stem.png`` (+ ``stem_atlas.npz``).

    Files go to a temporary folder inside ``out_dir`` first and are renamed into place.
    """
    import trimesh

    out_dir = Path(out_dir)
    mesh = to_textured_trimesh(baked, texture, transform)
    tmp = Path(mkdtemp(prefix=f".{stem}.", dir=out_dir))
    try:
        # The atlas is PNG-encoded once, for the GLB (~0.7 s of zlib for 2048², which releases
        # the GIL); the OBJ's stem.png is the same bytes taken out of the GLB, its own export
        # (text, beside the GLB's on the other core) given a 1x1 stand-in to encode instead
        from concurrent.futures import ThreadPoolExecutor

        from PIL import Image

        obj_mesh = mesh.copy()  # its own object: trimesh caches per mesh
        obj_mesh.visual.material.baseColorTexture = Image.new("RGB", (1, 1))
        with ThreadPoolExecutor(1) as ex:
            glb = ex.submit(mesh.export, file_type="glb")
            text, files = trimesh.exchange.obj.export_obj(obj_mesh, include_texture=True, return_texture=True,
                                                          mtl_name=f"{stem}.mtl")
            glb_bytes = glb.result()
        (tmp / f"{stem}.glb").write_bytes(glb_bytes)
        (tmp / f"{stem}.obj").write_text(text)
        atlas_png = glb_image(glb_bytes)
        png = None
        for name, data in files.items():
            if name.endswith(".png"):
                if atlas_png is None:
                    raise MeshError(f"the textured GLB written for {out_dir} holds no image; cannot write {stem}.png")
                data = atlas_png
                png = f"{stem}.png"
                if name != png:  # trimesh names the image after the material; keep ours
                    data_txt = files.get(f"{stem}.mtl")
                    if data_txt is not None:
                        files[f"{stem}.mtl"] = data_txt.replace(name.encode(), png.encode())
                    name = png
                (tmp / name).write_bytes(data)
        mtl = files.get(f"{stem}.mtl")
        if mtl is not None:
            (tmp / f"{stem}.mtl").write_bytes(_white_mtl(mtl))
        np.savez(tmp / f"{stem}_atlas.npz", vertices=baked.vertices.astype(np.float32),
                 faces=baked.faces.astype(np.int32), uv=baked.uv.astype(np.float32),
                 normals=(np.zeros((0, 3), np.float32) if baked.normals is None else baked.normals))
        paths = {}
        for key, name in (("glb", f"{stem}.glb"), ("obj", f"{stem}.obj"), ("mtl", f"{stem}.mtl"),
                          ("texture", png), ("atlas", f"{stem}_atlas.npz")):
            if name is None or not (tmp / name).exists():
                continue
            os.replace(tmp / name, out_dir / name)
            paths[key] = out_dir / name
        return paths
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def glb_image(glb: bytes, index: int = 0) -> bytes | None:
    """The encoded bytes (PNG or JPEG) of image ``index`` embedded in a binary glTF, or None
    when it has none. Reads the GLB container (12-byte header, JSON chunk, BIN chunk) and the
    image's bufferView; written here because trimesh has no reader for one image alone."""
    import struct

    if len(glb) < 20 or glb[:4] != b"glTF":
        return None
    n_json = struct.unpack_from("<I", glb, 12)[0]
    tree = json.loads(glb[20:20 + n_json])
    images = tree.get("images") or []
    if index >= len(images) or "bufferView" not in images[index]:
        return None
    at = 20 + n_json
    if at + 8 > len(glb):
        return None
    n_bin = struct.unpack_from("<I", glb, at)[0]
    binary = glb[at + 8:at + 8 + n_bin]
    view = tree["bufferViews"][images[index]["bufferView"]]
    start = int(view.get("byteOffset", 0))
    return bytes(binary[start:start + int(view["byteLength"])])


def _white_mtl(mtl: bytes) -> bytes:
    """trimesh writes the PBR material's default Kd 0.4, which viewers multiply into map_Kd."""
    out = []
    for line in mtl.decode().splitlines():
        key = line.split(" ", 1)[0]
        if key == "Kd":
            line = "Kd 1.0 1.0 1.0"
        elif key in ("Ka", "Ks"):
            line = f"{key} 0.0 0.0 0.0"
        out.append(line)
    return ("\n".join(out) + "\n").encode()


def model_albedo_fn(model, image_rgb: np.ndarray, device, body=None) -> AlbedoFn:
    """Encode ``image_rgb`` (S, S, 3) uint8 once; return points (N, 3) -> albedo (N, 3).

    ``body``: the result's fitted body (BodySDF), which a body-prior network needs."""
    import torch

    from ..io.images import square_resize

    size = model.cfg.image_size
    img = square_resize(image_rgb, size) if image_rgb.shape[:2] != (size, size) else image_rgb
    x = torch.from_numpy(img).float().div(255.0).permute(2, 0, 1)[None].to(device)  # (1, 3, S, S)
    with torch.no_grad():
        enc = model.encode(x)
    if body is not None:
        enc.body = [body]

    def fn(points: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            p = torch.from_numpy(np.asarray(points, np.float32)).to(device)[None]  # (1, N, 3)
            return model.query(enc, p)[1][0].float().cpu().numpy()

    return fn


def upright_transform(offset):
    off = np.asarray(offset, np.float64)

    def tf(v):
        return (np.asarray(v, np.float64) * np.array([1.0, -1.0, -1.0]) + off).astype(np.float32)

    return tf


def read_result_dir(result_dir: Path) -> tuple[dict, dict]:
    """Return (result.json record, surface.npz arrays) of a reconstruction, or raise MeshError."""
    result_dir = Path(result_dir)
    rj, sz = result_dir / "result.json", result_dir / "surface.npz"
    if not rj.exists() or not sz.exists():
        raise MeshError(f"{result_dir} is not a phorhum result directory (needs result.json and "
                        "surface.npz, as written by `phorhum reconstruct`)")
    try:
        record = json.loads(rj.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise MeshError(f"{rj} does not parse ({exc}); re-run `phorhum reconstruct`") from None
    try:
        with np.load(sz) as z:
            surf = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - any unreadable npz
        raise MeshError(f"{sz} cannot be read ({exc.__class__.__name__}); re-run `phorhum reconstruct`") from None
    for k in ("vertices", "faces"):
        if k not in surf:
            raise MeshError(f"{sz} has no {k!r}; re-run `phorhum reconstruct`")
    if len(surf["faces"]) == 0:
        raise MeshError(f"{sz} holds an empty mesh; nothing to bake or render")
    return record, surf


def resolve_model(record: dict, checkpoint, device, model):
    """Model to query: the given one, --checkpoint, result.json's, the shipped one, or None."""
    from ..io.checkpoints import DEFAULT_WEIGHTS, load_model

    if model is not None:
        return model
    ck = checkpoint if checkpoint is not None else record.get("checkpoint")
    if ck is None and not DEFAULT_WEIGHTS.exists():
        log.warning("no checkpoint recorded and no shipped weights: baking interpolated vertex albedo")
        return None
    return load_model(ck, device)


def photo_query_size(pa, size: int) -> int:
    """Texel query grid for a photo albedo: the power of two (512 ... ``size``) whose square holds
    at least 16 texels per pixel of the person in the photo (the matte's area, else the photo's).

    About half the atlas is the seen side, so that is >= 8 queries per photo pixel; more
    samples only interpolate the same pixels. The README photo (36k person pixels in a 548²
    crop) is baked from 1024² queries (560k) instead of 2048² (2.2 M)."""
    wm = getattr(pa, "weight_map", None)
    pixels = float((wm > 0).sum()) if wm is not None else float(pa.photo.shape[0] * pa.photo.shape[1])
    q = 1 << int(np.ceil(np.log2(max(np.sqrt(16.0 * max(pixels, 1.0)), 1.0))))
    return int(min(size, max(QUERY_SIZE, q)))


def bake_result_dir(result_dir: str | Path, size: int = 2048, device="cpu", progress: ProgressFn | None = None,
                    model=None, checkpoint: str | Path | None = None,
                    max_faces: int = MAX_FACES, albedo: str | None = None, photo_albedo=None,
                    layout: AtlasLayout | Callable[[int], AtlasLayout] | None = None) -> dict[str, Path]:
    """Bake the albedo atlas of a reconstruction folder in place; return name -> path.

    ``albedo`` ``network``: re-encodes ``input.png`` with ``model`` (or the checkpoint named in
    result.json) and queries the albedo field per texel. ``photo``: the de-lit photo
    (:mod:`.photo_albedo`, from ``photo.png``) sampled on a grid fine enough for the photo
    (:func:`photo_query_size`), the
    colour-matched network albedo where the camera did not see. None: what result.json's
    ``albedo`` says (``network`` for results older than the photo albedo). Writes
    mesh_textured.{glb,obj,mtl,png} and mesh_textured_atlas.npz in the same Y-up frame as
    mesh_albedo.glb, and records the source as result.json's ``atlas_albedo``.
    ``photo_albedo``: the folder's :class:`~.photo_albedo.PhotoAlbedo` when the caller already
    has it (``reconstruct --texture``: the one it made the vertex albedo with), else rebuilt
    from the folder's files. ``layout``: the geometry half of the bake made ahead
    (:class:`AtlasLayout`), or a function of the query grid's size that returns it (waiting for
    it where it is still being made); one that does not fit is made afresh.
    """
    import torch

    from ..io.images import load_image
    from .photo_albedo import check_source, photo_albedo_of_result

    result_dir = Path(result_dir)
    record, surf = read_result_dir(result_dir)
    albedo = check_source(albedo or record.get("albedo", "network"))
    device = torch.device(device) if not isinstance(device, torch.device) else device
    fn = None
    query_size = QUERY_SIZE
    if albedo == "photo":
        fn = photo_albedo if photo_albedo is not None else photo_albedo_of_result(result_dir, surf)
        query_size = photo_query_size(fn, size)
        model = None
    else:
        model = resolve_model(record, checkpoint, device, model)
    if model is not None:
        model = model.to(device).eval()
        body = None
        if getattr(model.cfg, "prior", "ellipsoid") == "body":
            from ..body.field import body_sdf_of_result

            body = body_sdf_of_result(result_dir)
        fn = model_albedo_fn(model, load_image(result_dir / "input.png"), device, body)
    if callable(layout):
        layout = layout(query_size)
    baked = bake_albedo(surf["vertices"], surf["faces"], size=size, albedo_fn=fn,
                        vertex_albedo=surf.get("albedo"), normals=surf.get("normals"),
                        max_faces=max_faces, query_size=query_size, progress=progress, layout=layout)
    offset = record.get("upright_offset")
    tf = upright_transform(offset) if offset is not None else None
    # The atlas npz keeps camera-frame vertices (relight and composite work in that frame).
    paths = write_textured(baked, result_dir, "mesh_textured", transform=tf)
    _record_atlas_albedo(result_dir, record, albedo)
    return {f"mesh_textured_{k}" if k not in ("texture",) else "albedo_atlas": p for k, p in paths.items()}


def _record_atlas_albedo(result_dir: Path, record: dict, albedo: str) -> None:
    """Write ``atlas_albedo`` into result.json (atomically) when it changed."""
    if record.get("atlas_albedo") == albedo:
        return
    from ..io.atomic import mkstemp

    record = {**record, "atlas_albedo": albedo}
    fd, tmp = mkstemp(prefix=".result.", suffix=".json", dir=result_dir)
    with os.fdopen(fd, "w") as fh:
        json.dump(record, fh, indent=1)
    os.replace(tmp, result_dir / "result.json")


def bake_mesh_file(mesh_path: str | Path, out_dir: str | Path, size: int = 2048,
                   max_faces: int = MAX_FACES, progress: ProgressFn | None = None) -> dict[str, Path]:
    """Bake a vertex-coloured mesh file (GLB/OBJ/PLY) into a textured one; return name -> path."""
    import trimesh

    mesh_path = Path(mesh_path)
    if not mesh_path.exists():
        raise MeshError(f"{mesh_path}: no such file; pass a mesh (.glb/.obj/.ply) or a result directory")
    try:
        mesh = trimesh.load(mesh_path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds
        raise MeshError(f"{mesh_path} cannot be read as a mesh ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f"{mesh_path} has no triangles; pass a surface mesh")
    vis = mesh.visual
    if isinstance(vis, trimesh.visual.TextureVisuals):
        vis = vis.to_color()
    colors = np.asarray(vis.vertex_colors, np.float64)[:, :3] / 255.0 if vis.kind is not None else None
    if colors is None or len(colors) != len(mesh.vertices):
        raise MeshError(f"{mesh_path} has no vertex colours to bake; pass a phorhum result directory "
                        "instead (its network gives the albedo)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    baked = bake_albedo(mesh.vertices, mesh.faces, size=size, vertex_albedo=colors,
                        normals=mesh.vertex_normals, max_faces=max_faces, progress=progress)
    return write_textured(baked, out_dir, f"{mesh_path.stem}_textured")
