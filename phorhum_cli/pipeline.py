"""reconstruct: load -> detect/crop -> encode -> octree mesh -> colour -> (bake) -> write.

The command line (``phorhum reconstruct``) is a thin layer over :func:`reconstruct`.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from .config import MeshConfig
from .errors import OutputError, PhorhumError
from .io.atomic import staged_dir

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]

RESULT_FORMAT = "phorhum-result/1"
LIGHT_FORMAT = "phorhum-light/1"


@dataclass
class Reconstruction:
    """A reconstructed person, in the camera frame of :mod:`phorhum_cli.camera`."""

    vertices: np.ndarray
    """(V, 3) float32 metres."""
    faces: np.ndarray
    """(F, 3) int64, counter-clockwise seen from outside."""
    albedo: np.ndarray
    """(V, 3) float32 in [0, 1]: unshaded surface colour a."""
    normals: np.ndarray
    """(V, 3) float32 unit: n = grad d / |grad d|."""
    shading: np.ndarray
    """(V, 3) float32 >= 0: s(n, l)."""
    shaded: np.ndarray
    """(V, 3) float32 in [0, 1]: a * s, clipped."""
    code: np.ndarray
    """(L,) float32 illumination code l of the input image."""
    image: np.ndarray
    """(S, S, 3) uint8: the square crop the network saw."""
    timings: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)


NORMALS_BATCH = 8192
"""Vertices per autograd batch of the colour pass (albedo + SDF gradient): the activations of
8,192 points stay in cache; at 32,768 the pass over the README photo's 43k vertices took
2.4 s against 1.8 s (mean of 4 alternating runs each, 2 cores)."""


def _batched_query(model, enc, points: np.ndarray, device, batch: int, normals: bool = False):
    outs = []
    for i in range(0, len(points), batch):
        p = torch.from_numpy(points[i:i + batch]).float().to(device)[None]  # (1, n, 3)
        if normals:
            sdf, alb, grad = model.query_with_normals(enc, p)
            outs.append((alb[0].detach().float().cpu().numpy(), grad[0].detach().float().cpu().numpy(),
                         sdf[0].detach().float().cpu().numpy().reshape(-1)))
        else:
            with torch.no_grad():
                outs.append(model.query_sdf(enc, p)[0].cpu().numpy())
    if normals:  # albedo (N, 3), SDF gradient (N, 3), SDF (N,)
        return tuple(np.concatenate([o[i] for o in outs]) for i in range(3))
    return np.concatenate(outs)


def reconstruct_image(model, image_rgb: np.ndarray, mesh_cfg: MeshConfig = MeshConfig(),
                      device: str | torch.device = "cpu", progress: ProgressFn | None = None,
                      body=None, silhouette: np.ndarray | None = None,
                      on_surface: Callable[[np.ndarray, np.ndarray], None] | None = None) -> Reconstruction:
    """Reconstruct one square, person-centred crop (S, S, 3) uint8 into a coloured mesh.

    ``body``: the fitted body as a :class:`~phorhum_cli.body.field.BodySDF` (depth-normalised,
    in this crop's camera), required by body-prior networks. ``silhouette``: the person's matte
    (M, M) in [0, 1] in this crop's frame (any M; the crop's padding outside the photo set to 1,
    :func:`~phorhum_cli.geometry.silhouette.photo_matte`): with ``mesh_cfg.silhouette`` the
    surface is kept inside its cone (:mod:`phorhum_cli.geometry.silhouette`). ``on_surface``
    is called with the final vertices (V, 3) and faces (F, 3) as soon as they exist (V > 0),
    before the colour pass (``reconstruct`` starts rigging the avatar there).
    """
    from .geometry.octree import Prior, extract_mesh
    from .io.images import square_resize
    from .io.memory import keep_freed_memory, resume_gc
    from .model.fields import bf16_native

    keep_freed_memory()  # query batches reuse freed buffers instead of faulting pages in again
    resume_gc()  # the start-up (imports, model, body fit) is over: the collector runs again

    device = torch.device(device)
    model = model.to(device).eval()
    size = model.cfg.image_size
    crop = square_resize(image_rgb, size) if image_rgb.shape[:2] != (size, size) else image_rgb
    t0 = time.perf_counter()
    x = torch.from_numpy(crop).float().div(255.0).permute(2, 0, 1)[None].to(device)  # (1, 3, S, S)
    with torch.no_grad():
        enc = model.encode(x)
    if body is not None:
        enc.body = [body]
    t1 = time.perf_counter()

    hull = None
    if silhouette is not None and mesh_cfg.silhouette:
        from .geometry.silhouette import SilhouetteBound, carved_field, smooth_max

        hull = SilhouetteBound(silhouette, mesh_cfg.silhouette_margin)
        if hull.empty:
            hull = None  # an empty matte says nothing: do not carve everything away

    inflate = mesh_cfg.silhouette_inflate if hull is not None else 0.0

    def sdf(points: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            p = torch.from_numpy(points).to(device)[None]  # (1, N, 3)
            d = model.query_sdf(enc, p)[0].float().cpu().numpy()
        if hull is None:
            return d
        return carved_field(d, hull(points), mesh_cfg.silhouette_blend, inflate, mesh_cfg.silhouette_inflate_band)

    prior = None
    if body is not None and model.cfg.prior == "body":
        # sdf = d_body + s * bound(f) with bound(f) in [-r, c] (fields.bound_residual): no surface
        # farther than r outside the body or than c inside it (for a residual scale s >= 0)
        s = float(model.field.residual_scale)
        grow, carve = model.cfg.body_residual, model.cfg.carve_bound
        if s < 0:
            grow, carve = carve, grow
        prior = Prior(body.distance, abs(s) * grow + inflate, abs(s) * carve, hull=hull, blend=mesh_cfg.silhouette_blend)
    bf16 = mesh_cfg.precision == "bf16" or (mesh_cfg.precision == "auto" and device.type == "cpu" and bf16_native())
    model.field.frozen_bf16 = bf16
    blend0 = model.blend_evaluations
    try:
        mesh = extract_mesh(sdf, mesh_cfg, progress=progress, prior=prior)
    finally:
        model.field.frozen_bf16 = False
    blend_queries = model.blend_evaluations - blend0
    mesh.vertices, mesh.faces = drop_floaters(mesh.vertices, mesh.faces, body=body)
    t2 = time.perf_counter()
    V = len(mesh.vertices)
    if V and on_surface is not None:
        on_surface(mesh.vertices, mesh.faces)
    if V:
        # bf16: the colour pass's layers in bfloat16 too (autocast; the body, feature and Fourier
        # inputs stay float32): on the example photo 0.37-0.49 s instead of 0.77-0.80 s, normals
        # 0.16 deg from float32's on average (99th percentile 0.8 deg), albedo 0.0008 (max 0.004)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            albedo, grad, d_net = _batched_query(model, enc, mesh.vertices, device, NORMALS_BATCH, normals=True)
        nrm = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-8)
        if hull is not None:  # where the cone made the surface, its normal is the cone's: blended
            # with the field's by the smooth maximum's gradient weights
            hv = hull(mesh.vertices)
            _, w = smooth_max(d_net, hv, mesh_cfg.silhouette_blend)
            cut = w < 1.0
            if cut.any():
                mix = w[cut, None] * nrm[cut] + (1.0 - w[cut, None]) * hull.normals(mesh.vertices[cut])
                nrm[cut] = mix / np.maximum(np.linalg.norm(mix, axis=1, keepdims=True), 1e-8)
        with torch.no_grad():
            s = model.shade(torch.from_numpy(nrm).float().to(device)[None], enc.code)[0].cpu().numpy()
    else:
        albedo = np.zeros((0, 3), np.float32)
        nrm = np.zeros((0, 3), np.float32)
        s = np.zeros((0, 3), np.float32)
    t3 = time.perf_counter()
    return Reconstruction(
        vertices=mesh.vertices, faces=mesh.faces, albedo=albedo.astype(np.float32),
        normals=nrm.astype(np.float32), shading=s.astype(np.float32),
        shaded=np.clip(albedo * s, 0.0, 1.0).astype(np.float32),
        code=enc.code[0].detach().cpu().numpy().astype(np.float32), image=crop,
        timings={"encode_s": t1 - t0, "octree_s": t2 - t1, "colour_s": t3 - t2},
        stats={"queries": mesh.stats.queries, "dense_queries": mesh.stats.dense_queries,
               "silhouette": hull is not None, "precision": "bf16" if bf16 else "fp32",
               "body_band_queries": mesh.stats.prior_queries, "blend_queries": blend_queries,
               "full_grid_fraction": mesh.stats.queries / (mesh_cfg.resolution + 1) ** 3,
               "query_fraction": mesh.stats.fraction, "vertices": V, "faces": int(len(mesh.faces))},
    )


def drop_floaters(vertices: np.ndarray, faces: np.ndarray, keep_fraction: float = 0.05,
                  body=None, body_touch: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """Remove connected components smaller than ``keep_fraction`` of the largest one, and, with a
    fitted ``body`` (BodySDF), every component that does not come within ``body_touch`` metres
    of it: clothing and hair lie on the body, a blob beside a hand does not.

    A learned SDF leaves small detached blobs in empty space; a person is one large component
    (a held object or a separated hand stays when it is sizeable). Returns compacted
    (vertices (V', 3), faces (F', 3)).
    """
    import trimesh

    if len(faces) == 0:
        return vertices, faces
    labels = trimesh.graph.connected_component_labels(trimesh.graph.face_adjacency(faces), node_count=len(faces))
    counts = np.bincount(labels)
    keep = counts[labels] >= keep_fraction * counts.max()
    if body is not None and len(counts) > 1:
        import torch

        with torch.no_grad():
            d = body.features(torch.from_numpy(np.asarray(vertices, np.float32)))[:, 0].abs().numpy()  # (V,)
        near = np.full(len(counts), np.inf)
        np.minimum.at(near, labels, d[faces].min(1))
        touching = near[labels] <= body_touch
        if touching.any():
            keep &= touching
    if keep.all():
        return vertices, faces
    f = faces[keep]
    used = np.unique(f)
    remap = np.full(len(vertices), -1, np.int64)
    remap[used] = np.arange(len(used))
    return vertices[used], remap[f]


def render_previews(rec: Reconstruction, size: int = 512) -> dict[str, np.ndarray]:
    """Front and back renders of normals, albedo and shaded colour: name -> (H, W, 3) float."""
    from .render.mesh_render import normals_to_rgb, render_mesh, turn_around

    out = {}
    if len(rec.faces) == 0:
        return out
    back_v = turn_around(rec.vertices)
    back_n = rec.normals * np.array([-1.0, 1.0, -1.0], np.float32)  # normals turn with the mesh
    vals = {"normals": (normals_to_rgb(rec.normals), normals_to_rgb(back_n)),
            "albedo": (rec.albedo, rec.albedo), "shaded": (rec.shaded, rec.shaded)}
    for side, verts, k in (("front", rec.vertices, 0), ("back", back_v, 1)):
        stacked = np.concatenate([vals["normals"][k], vals["albedo"][k], vals["shaded"][k]], axis=1)
        img, mask = render_mesh(verts, rec.faces, stacked, size, size)
        for j, name in enumerate(("normals", "albedo", "shaded")):
            rgb = img[..., 3 * j:3 * j + 3]
            rgb[~mask] = 1.0  # white background
            out[f"{side}_{name}"] = rgb
    return out


_PREFETCHED: set[str] = set()


def prefetch_body_setup(device) -> threading.Thread | None:
    """Start building, in a worker thread, what the body-prior path needs after detection: the
    Anny body, the body field's kernel (``body.field.prepare``) and trimesh's import (mesh
    clean-up and writing; ~0.6 s). The body comes first (~0.1 s, no Warp): the main thread's
    ``get_body`` waits on the same lock instead of building twice and fits it while Warp's
    import (~0.8 s, mostly Python, so it shares the GIL with the fit) and trimesh's follow here;
    the photo's detection runs in its own process meanwhile (``body.detection``). Not a daemon, so a
    run that fails early still lets it finish before the interpreter shuts down. Once per
    device and process; returns the thread (None when already started)."""
    key = str(device)
    if key in _PREFETCHED:
        return None
    _PREFETCHED.add(key)

    def work() -> None:
        try:
            from .body.field import prepare

            prepare(device)
            import trimesh  # noqa: F401
        except Exception:  # the main thread redoes what failed, and reports it there
            log.debug("prefetch of the body set-up failed", exc_info=True)

    thread = threading.Thread(target=work, name="phorhum-prefetch")
    thread.start()
    return thread


def find_person_crop(image: np.ndarray, name: str, matte: bool = False):
    """Detection seam: the person's square crop, framed like the training renders, with the
    background whitened by the detector's segmentation when ``matte`` (the model's
    ``input_matte`` convention).

    Returns (crop (S, S, 3) uint8, crop info dict). The info's ``mask`` (the crop's matte) and
    ``landmark_crop`` (the picture the body fit finds its landmarks on,
    ``CropResult.landmark_crop``) are arrays, popped before it is written.
    """
    from .detect import crop_person  # raises NoPersonError naming the file

    return crop_and_info(crop_person(image, name=name, matte=matte), matte)


def crop_and_info(res, matte: bool):
    """(crop, crop info) of a ``detect.CropResult`` as :func:`find_person_crop` returns them."""
    return res.crop, {"box": [float(v) for v in res.box], "transform": res.transform, "matte": matte,
                      "mask": res.mask, "landmark_crop": res.landmark_crop()}


LIGHT_FROM = ("auto", "person", "scene")
"""Values of ``--light-from``: where in a photo its light is read (:func:`photo_light`)."""


SMALL_PERSON_PX = 128
"""A person shorter than this in the photo (pixels of the detector's box) gets a warning: the
shipped network reads a 128² crop in which a standing person is ~115 px tall, so a smaller one
is upsampled (blurred) into it, and the photo albedo holds no more detail than that."""


def small_person_warning(crop_info: dict | None) -> str | None:
    """The warning for a person too small in the photo to reconstruct in detail, or None."""
    if not crop_info or "box" not in crop_info:
        return None
    h = float(crop_info["box"][3]) - float(crop_info["box"][1])
    if h >= SMALL_PERSON_PX:
        return None
    return (f"the person is only {h:.0f} px tall in the photo: the network reads them upsampled and their "
            f"colours and details come out blurred; use a photo where they are at least {SMALL_PERSON_PX} px tall")


def check_light_from(light_from: str) -> str:
    """``light_from`` if it is one of LIGHT_FROM, else ConfigError (before any work is done)."""
    from .errors import ConfigError

    if light_from not in LIGHT_FROM:
        raise ConfigError(f"--light-from {light_from!r}: use one of {', '.join(LIGHT_FROM)}")
    return light_from


def photo_light(model, image: np.ndarray, name: str, device="cpu", light_from: str = "auto") -> tuple[np.ndarray, str]:
    """The illumination code (L,) of a photo used as a light source, and where it was read:
    ``"person"`` or ``"scene"``.

    The encoder learnt its light from person crops framed as ``detect`` frames them, so a photo
    with a person in it is read from that crop (matted as the model's input is): exactly the
    code ``reconstruct`` estimates for that photo, so relighting with a photo and with its
    reconstruction's ``light.json`` agree. A photo without a person (``auto``, or ``scene``
    always) is read from its centre square, which the encoder has not seen the like of
    (``light.code.exposure_gain`` keeps such a light in range). ``person`` requires one
    (NoPersonError otherwise).
    """
    from .errors import NoPersonError
    from .light import estimate_light

    if check_light_from(light_from) != "scene":
        try:
            crop, _ = find_person_crop(image, name=name, matte=model.cfg.input_matte)
        except NoPersonError:
            if light_from == "person":
                raise
        else:
            return estimate_light(model, crop, device, person=True), "person"
    return estimate_light(model, image, device), "scene"


def reconstruct(image_path: str | Path, out_dir: str | Path = "out", checkpoint: str | Path | None = None,
                resolution: int = 256, device: str = "auto", fmt: str = "glb", detect: bool = True,
                texture: bool = False, texture_size: int = 2048, overwrite: bool = False,
                progress: ProgressFn | None = None, model=None, albedo: str = "photo",
                silhouette: bool = True, precision: str = "auto", landmark_image: np.ndarray | None = None,
                early=None) -> dict:
    """Reconstruct ``image_path`` into ``out_dir/<stem>/``; return the result record (result.json).

    ``early``: a ``body.detection.EarlyDetection`` started on this image before torch was
    loaded (the command line does): its crop and landmarks are used where it has them, else
    detection runs here as without it.

    ``landmark_image``: with ``detect=False``, the picture (same size as the image) the body fit
    finds its landmarks on instead of the image itself: a group photo's person cut out without
    the whitening (``detect.crop.CropResult.landmark_crop``).

    ``silhouette``: keep the surface inside the cone of the detector's matte
    (``MeshConfig.silhouette``; on by default since the twenty-seventh session, see there). ``precision``: the meshing's
    arithmetic (``MeshConfig.precision``: auto, fp32 or bf16).

    ``albedo``: ``photo`` (the seen side de-lit from the full-resolution photo,
    :mod:`phorhum_cli.texture.photo_albedo`) or ``network`` (the albedo field alone) for the
    meshes, previews and ``surface.npz``'s ``albedo``; both are kept in ``surface.npz``.

    Everything is written into a temporary folder next to the target and renamed at the end,
    so a failure leaves no partial output. An existing result folder is kept unless
    ``overwrite``.
    """
    from .io.checkpoints import load_model, resolve_device
    from .io.images import check_writable_dir, load_image, save_png
    from .io.meshes import FORMATS, camera_to_upright, write_mesh

    from .errors import ConfigError

    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not supported; use one of {', '.join(FORMATS)}")
    from .texture.photo_albedo import check_source

    check_source(albedo)
    mesh_cfg = MeshConfig(resolution=resolution, silhouette=silhouette, precision=precision)
    image_path = Path(image_path)
    image = load_image(image_path)
    out_root = check_writable_dir(out_dir)
    target = out_root / image_path.stem
    if target.exists() and not overwrite:
        raise OutputError(f"{target} already exists; pass --overwrite to replace it or choose another --out")
    dev = resolve_device(device)
    if model is None:
        model = load_model(checkpoint, dev)
    if model.cfg.prior == "body":
        prefetch_body_setup(dev)
    crop_info = None
    detected = None  # body.detection.Detected: the crop and landmarks found by the early process
    if detect and early is not None:
        detected = early.result(image_path)
        if detected is not None and (detected.matte != bool(model.cfg.input_matte)
                                     or tuple(detected.image_shape) != tuple(image.shape)):
            detected = None  # made for another network's input or another picture: redo it here
    if detected is not None:
        crop, crop_info = crop_and_info(detected.crop, model.cfg.input_matte)
    elif detect:
        crop, crop_info = find_person_crop(image, name=str(image_path), matte=model.cfg.input_matte)
    else:
        crop = image
    body_fit = None
    body_field = None
    fallback = False
    warnings: list[str] = []  # also in result.json: what the user should know about this result
    small = small_person_warning(crop_info)
    if small is not None:
        warnings.append(small)
        log.warning("%s: %s", image_path, small)
    if model.cfg.prior == "body":  # fit the Anny body first: the network reconstructs around it
        from .body.field import body_sdf
        from .body.model import get_body
        from .body.photo import PhotoFit, fit_crop

        body_model = get_body(dev)
        t_fit = time.perf_counter()
        from .errors import NoPersonError

        try:
            if landmark_image is not None and np.shape(landmark_image) != np.shape(crop):
                raise ConfigError(f"the landmark picture is {np.shape(landmark_image)}, the image {np.shape(crop)}")
            fit, lm, t_lm = fit_crop(body_model, (crop_info or {}).get(
                                         "landmark_crop", crop if landmark_image is None else landmark_image),
                                     None if crop_info is None else crop_info["mask"],
                                     str(image_path), progress=progress,
                                     transform=None if crop_info is None else crop_info["transform"],
                                     image_shape=image.shape, detected=detected)
        except NoPersonError as exc:  # detected, but Pose finds no landmarks in the crop
            fit, lm, t_lm = None, None, 0.0
            fit_error = str(exc)
        if fit is not None:
            from .body.photo import unseen_parts

            unseen = unseen_parts(lm)
            if unseen:
                warnings.append(f"the photo does not show the person's {unseen[0]} (MediaPipe finds none of "
                                "their landmarks where they could be): they are guessed, not reconstructed; "
                                "phorhum is made for full-body photos")
                log.warning("%s: %s", image_path, warnings[-1])
            body_fit = PhotoFit(fit=fit, landmarks=lm, crop=crop,
                                crop_info={k: v for k, v in (crop_info or {}).items()
                                           if k not in ("mask", "landmark_crop")},
                                seconds={"landmarks": t_lm, "fit": fit.seconds})
            body_field = body_sdf(body_model, fit.params)
            fit_error = (None if fit.converged else
                         f"the body fit did not converge (mean keypoint residual {fit.mean_residual_px:.1f} px)")
        fit_s = time.perf_counter() - t_fit
        if fit_error is not None:
            # A badly fitted body would drag the surface with it: fall back to the body-free
            # network (shipped beside the body one), or stop when there is none.
            from .io.checkpoints import BODY_FREE_WEIGHTS

            if not BODY_FREE_WEIGHTS.exists():
                raise PhorhumError(f"{image_path}: {fit_error} and no body-free network is installed; "
                                   "pass a photo where the whole person is clearly visible")
            log.warning("%s: %s; reconstructing with the body-free network %s instead", image_path,
                        fit_error, BODY_FREE_WEIGHTS.name)
            warnings.append(f"{fit_error}; reconstructed with the body-free network {BODY_FREE_WEIGHTS.name}")
            model = load_model(BODY_FREE_WEIGHTS, dev)
            checkpoint = BODY_FREE_WEIGHTS  # what bake / relight must reload for this result
            fallback = True
            body_fit = body_field = None
            if crop_info is not None and model.cfg.input_matte != crop_info["matte"]:
                crop, crop_info = find_person_crop(image, name=str(image_path), matte=model.cfg.input_matte)
    if crop_info is not None:
        crop_mask = crop_info.pop("mask", None)
        crop_info.pop("landmark_crop", None)
    silhouette = None
    if crop_info is not None and crop_mask is not None and model.cfg.input_matte:
        from .geometry.silhouette import photo_matte

        silhouette = photo_matte(crop_mask, crop_info["transform"], image.shape)
    # Work that needs the surface but no colour runs on the other core from the moment the
    # surface exists, in one worker thread (futures by name): untextured, the avatar's geometry
    # (pose refit, cut, weights), rigged while the colour pass, the photo albedo, the files and
    # the previews are made (started before the colour pass: the main thread waited ~0.7 s for
    # it at the end otherwise); with --texture, the bake's geometry half (quadric decimation,
    # then xatlas's unwrap, native code that releases the GIL) and then the avatar rigged on the
    # atlas mesh it makes.
    ahead: dict = {}

    def on_surface(vertices: np.ndarray, faces: np.ndarray) -> None:
        if not texture and body_fit is None:
            return
        from concurrent.futures import ThreadPoolExecutor

        ahead["pool"] = pool = ThreadPoolExecutor(1, thread_name_prefix="phorhum-ahead")
        if texture:
            from .texture.bake import MAX_FACES, decimate_for_atlas

            ahead["decimated"] = pool.submit(decimate_for_atlas, vertices.copy(), faces.copy(), MAX_FACES)
            return  # the unwrap follows once the photo albedo has said how fine the query grid is
        from .avatar.rig import rig_surface
        from .body.photo import depth_scale

        ahead["rig"] = pool.submit(rig_surface, body_model, body_fit.fit.params, vertices.astype(np.float64),
                                   faces.astype(np.int64), depth_scale(body_fit.fit.params),
                                   camera_to_upright(vertices)[1])
        pool.shutdown(wait=False)  # the job still runs; its result (or error) is taken below

    rec = reconstruct_image(model, crop, mesh_cfg, dev, progress, body=body_field, silhouette=silhouette,
                            on_surface=on_surface)
    if model.cfg.prior == "body" or fallback:
        rec.timings["body_fit_s"] = fit_s
    if len(rec.faces) == 0:
        raise PhorhumError(f"{image_path}: the network found no surface in the volume; "
                           "check that the photo shows a person (or try without --no-detect)")
    from .texture.photo_albedo import attach_photo_albedo

    body_canonical = None if body_field is None else body_field.rest_coordinates(rec.vertices)
    photo_parts = attach_photo_albedo(rec, image, None if crop_info is None else crop_info["transform"],
                                      None if crop_info is None else crop_mask, albedo,
                                      forward=None if body_fit is None else body_fit.fit.params.forward,
                                      body_canonical=body_canonical)
    if "decimated" in ahead:  # the unwrap for the query grid the bake will use, then the avatar
        from .texture.bake import QUERY_SIZE, layout_atlas, photo_query_size

        pool, decimated = ahead["pool"], ahead["decimated"]
        pa = photo_parts.get("photo_albedo")
        qs = photo_query_size(pa, texture_size) if albedo == "photo" and pa is not None else QUERY_SIZE
        ahead["layout"] = layout = pool.submit(lambda: layout_atlas(decimated.result(), texture_size, qs))
        if body_fit is not None:
            from .avatar.rig import rig_surface
            from .body.photo import depth_scale

            def rig_atlas():  # the atlas mesh's vertices as mesh_textured_atlas.npz keeps them
                lay = layout.result()
                av = lay.vertices[lay.vmap].astype(np.float32).astype(np.float64)
                return rig_surface(body_model, body_fit.fit.params, av, lay.atlas_faces.astype(np.int64),
                                   depth_scale(body_fit.fit.params), camera_to_upright(rec.vertices)[1])

            ahead["rig"] = pool.submit(rig_atlas)  # after the layout, in the same worker
        pool.shutdown(wait=False)

    with staged_dir(target) as tmp:
        files = {}
        save_png(tmp / "input.png", rec.image)
        files["input"] = "input.png"
        from .texture.photo_albedo import BODY_CANONICAL_KEY, MATTE_FILE, PHOTO_FILE

        save_png(tmp / PHOTO_FILE, photo_parts["photo"])
        files["photo"] = PHOTO_FILE
        if photo_parts["matte"] is not None:
            save_png(tmp / MATTE_FILE, np.repeat(photo_parts["matte"][..., None], 3, axis=-1))
            files["photo_matte"] = MATTE_FILE
        up, offset = camera_to_upright(rec.vertices)
        write_mesh(tmp / f"mesh_albedo.{fmt}", up, rec.faces, rec.albedo)
        write_mesh(tmp / f"mesh_shaded.{fmt}", up, rec.faces, rec.shaded)
        files["mesh_albedo"], files["mesh_shaded"] = f"mesh_albedo.{fmt}", f"mesh_shaded.{fmt}"
        extra = {} if body_canonical is None else {BODY_CANONICAL_KEY: body_canonical}
        np.savez(tmp / "surface.npz", vertices=rec.vertices, faces=rec.faces.astype(np.int32),
                 albedo=rec.albedo, normals=rec.normals, shading=rec.shading, code=rec.code,
                 albedo_network=photo_parts["albedo_network"], albedo_photo=photo_parts["albedo_photo"], **extra)
        files["surface"] = "surface.npz"
        from .light import save_fitted_light  # code + SH9 fit of s(n, l), Y-up like the meshes
        save_fitted_light(tmp / "light.json", model, rec.code, dev, source=str(image_path), gain=1.0,
                          checkpoint=None if checkpoint is None else str(checkpoint))
        files["light"] = "light.json"
        if body_fit is not None:  # the body the network reconstructed around, overlaying the meshes
            from .body.photo import write_body_files

            write_body_files(tmp, body_model, body_fit, str(image_path), offset, depth_normalise=True)
            files.update(body="body.json", body_mesh="body.glb", body_overlay="body_overlay.png")
        t = time.perf_counter()
        for name, img in render_previews(rec).items():
            save_png(tmp / f"preview_{name}.png", img)
            files[f"preview_{name}"] = f"preview_{name}.png"
        rec.timings["preview_s"] = time.perf_counter() - t
        record = {"format": RESULT_FORMAT, "image": str(image_path),
                  "checkpoint": None if checkpoint is None else str(checkpoint),
                  "resolution": resolution, "files": files, "crop": crop_info,
                  "prior": model.cfg.prior + (" (fallback: no usable body fit)" if fallback else ""),
                  "upright_offset": [float(v) for v in offset],
                  "upright_note": "meshes are Y-up: upright = diag(1,-1,-1) @ camera + offset; surface.npz is in the camera frame",
                  "albedo": albedo, "warnings": warnings, "timings": rec.timings, "stats": rec.stats}
        (tmp / "result.json").write_text(json.dumps(record, indent=1))
        if texture:
            from .texture import bake_result_dir
            t = time.perf_counter()
            baked = bake_result_dir(tmp, size=texture_size, device=dev, progress=progress, model=model,
                                    albedo=albedo, photo_albedo=photo_parts["photo_albedo"],
                                    layout=ahead["layout"].result() if "layout" in ahead else None)
            record["atlas_albedo"] = albedo
            record["files"].update({k: Path(v).name for k, v in baked.items()})
            record["timings"]["bake_s"] = time.perf_counter() - t
            (tmp / "result.json").write_text(json.dumps(record, indent=1))
        if body_fit is not None:  # the reconstruction rigged with its body (textured: the atlas mesh)
            from .avatar.animation import rig_result_dir

            t = time.perf_counter()
            rig_result_dir(tmp, overwrite=True, body=body_model,
                           rigged=ahead["rig"].result() if "rig" in ahead else None)
            record["files"]["avatar"] = "avatar.glb"
            record["timings"]["rig_s"] = time.perf_counter() - t
            (tmp / "result.json").write_text(json.dumps(record, indent=1))
    record["out_dir"] = str(target)
    return record


GROUP_FORMAT = "phorhum-group/1"


def reconstruct_group(image_path: str | Path, out_dir: str | Path = "out", checkpoint: str | Path | None = None,
                      resolution: int = 256, device: str = "auto", fmt: str = "glb", texture: bool = False,
                      texture_size: int = 2048, overwrite: bool = False, progress: ProgressFn | None = None,
                      model=None, config=None, fov_y_deg: float | None = None, albedo: str = "photo",
                      precision: str = "auto") -> dict:
    """Reconstruct every person of a group photo; return the group record (group.json).

    People are found by ``detect.crop_group`` (``config``: its ``GroupConfig`` thresholds) and
    numbered left to right. ``out_dir/<stem>_group/`` gets each person's training-framed crop
    (``<stem>_person<i>.png``, matted like the model's inputs), its mask in the crop, and
    ``group.json`` (box, mask files, crop transform, result folder per person, and
    the people skipped with why). Each crop is then reconstructed by :func:`reconstruct` into
    ``out_dir/<stem>_person<i>/``. Existing folders are kept unless ``overwrite``.

    Each person also gets a ``placement`` in the photo's own camera (``composite.placement``:
    vertical field of view ``fov_y_deg``, phorhum's 43.6 degrees unless given), from its fitted
    body's distance, with everyone whose feet are in the picture stood on one ground plane;
    ``phorhum composite`` reads these to put the group back together.
    """
    import os

    from .detect import crop_group, save_crop
    from .io.atomic import mkstemp
    from .io.checkpoints import load_model, resolve_device
    from .io.images import check_writable_dir, load_image, save_png

    MeshConfig(resolution=resolution, precision=precision)  # a bad setting fails before anything is written
    image_path = Path(image_path)
    image = load_image(image_path)
    out_root = check_writable_dir(out_dir)
    stem = image_path.stem
    group_dir = out_root / f"{stem}_group"
    dev = resolve_device(device)
    if model is None:
        model = load_model(checkpoint, dev)
    crops, skipped = crop_group(image, name=str(image_path), config=config, matte=model.cfg.input_matte)
    targets = [group_dir] + [out_root / f"{stem}_person{i}" for i in range(len(crops))]
    for t in targets:
        if t.exists() and not overwrite:
            raise OutputError(f"{t} already exists; pass --overwrite to replace it or choose another --out")
    people = []
    with staged_dir(group_dir) as tmp:
        for i, c in enumerate(crops):
            name = f"{stem}_person{i}"
            save_crop(c, tmp, name)
            people.append({"index": i, "box": [round(float(v), 2) for v in c.box], "score": c.extra.get("score"),
                           "crop": f"{name}.png", "mask": f"{name}_mask.png", "transform": c.transform,
                           "full_height": round(float(c.full_height), 2), "partial": c.partial,
                           "result": None})
    import hashlib

    from .composite.placement import PhotoCamera, align_to_ground, composite_placement, person_placement

    cam = PhotoCamera.from_fov(image.shape[1], image.shape[0], fov_y_deg)
    record = {"format": GROUP_FORMAT, "image": str(image_path), "count": len(people), "people": people,
              "image_sha256": hashlib.sha256(image_path.read_bytes()).hexdigest(),
              "camera": cam.record(), "ground_m": None,
              "skipped": [{"box": [round(float(v), 2) for v in s.box], "score": round(float(s.score), 3),
                           "reason": s.reason} for s in skipped]}

    def write_record() -> None:
        fd, tmp_json = mkstemp(prefix=".group.", suffix=".json", dir=group_dir)
        with os.fdopen(fd, "w") as fh:
            json.dump(record, fh, indent=1)
        os.replace(tmp_json, group_dir / "group.json")

    write_record()
    for p in people:
        rec = reconstruct(group_dir / p["crop"], out_root, checkpoint=checkpoint, resolution=resolution,
                          device=device, fmt=fmt, detect=False, texture=texture, texture_size=texture_size,
                          overwrite=overwrite, progress=progress, model=model, albedo=albedo, precision=precision,
                          landmark_image=crops[p["index"]].landmark_crop())
        p["result"] = Path(rec["out_dir"]).name
        p["stats"], p["seconds"] = rec["stats"], round(sum(rec["timings"].values()), 2)
        p["placement"] = person_placement(p["transform"], cam, _result_vertices(rec["out_dir"]),
                                          _body_translation(rec["out_dir"]))
        write_record()
    if people:
        record["ground_m"] = align_to_ground([p["placement"] for p in people], [not p["partial"] for p in people])
        for p in people:
            p["composite"] = composite_placement(p["placement"])
        write_record()
    record["out_dir"] = str(group_dir)
    return record


def _result_vertices(result_dir) -> np.ndarray:
    """(V, 3) camera-frame vertices of a reconstruction folder."""
    with np.load(Path(result_dir) / "surface.npz") as z:
        return z["vertices"]


def _body_translation(result_dir) -> np.ndarray | None:
    """(3,) the fitted body's translation (m, crop camera) of a reconstruction, or None without a fit."""
    path = Path(result_dir) / "body.json"
    if not path.exists():
        return None
    from .body.params import read_body

    return np.asarray(read_body(path)[0].translation, np.float64)
