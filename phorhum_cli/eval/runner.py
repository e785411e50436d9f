"""Evaluate checkpoints on a test set: reconstruct each example, score it, write the report.

An example is one picture of one person with its ground truth (what ``phorhum synth`` writes):
the input image, front albedo and normal maps, mask and the camera-frame mesh with vertex albedo.

Per example (paper §4.1):
* **3D metrics** after similarity ICP of the reconstruction onto the GT mesh (scale/depth
  ambiguity removed), see :mod:`phorhum_cli.eval.metrics`;
* **image metrics** of the *unaligned* reconstruction rendered under the phorhum camera (the
  "assumed camera model"): rendered normals ((n + 1) / 2) vs the GT normal map, albedo render vs
  the GT albedo map, shaded render vs the input image. Both images are black outside their own
  mask and are compared inside the *union* of the two masks, so missing and extra surface both
  count. Back metrics (``back_*``, normals and albedo only: a back photo does not exist) compare
  renders of both meshes turned 180 degrees about the vertical axis through the GT mesh centre.
* **roughness** of the front normals: mean angle between neighbouring pixels' normals of the
  rendered prediction and of the GT normal map, both over the *intersection* of the two masks
  (the same pixels), and their ratio (1.0 = as smooth as the truth).
* **what the union costs** (:func:`front_overlap_scores`): the front masks' 2D IoU, the pixels
  missed and added, the three images' PSNR inside both masks, and ``albedo_psnr_true_vertex``,
  the true mesh's own vertex albedo scored like the reconstruction's (the ceiling of A PSNR).
"""
from __future__ import annotations

import glob
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..config import MeshConfig
from ..errors import ConfigError, DatasetError, OutputError
from . import metrics as M
from .icp import icp_similarity

log = logging.getLogger(__name__)
ProgressFn = Callable[[str, int, int], None]

RESULTS_FORMAT = "phorhum-eval/1"
IMAGE_KEYS = ("normals", "shaded", "albedo")
"""Image-metric groups in the paper's column order."""


@dataclass
class Example:
    """One test picture with its ground truth, all in the camera frame of phorhum_cli.camera."""

    name: str
    image: np.ndarray
    """(R, R, 3) uint8 input picture."""
    albedo_front: np.ndarray
    """(R, R, 3) uint8 GT albedo seen from the camera."""
    normal_front: np.ndarray
    """(R, R, 3) float32 GT unit normals in [-1, 1] (0 outside the person)."""
    mask: np.ndarray
    """(R, R) bool person mask."""
    vertices: np.ndarray
    """(V, 3) float32 GT mesh, metres."""
    faces: np.ndarray
    """(F, 3) int GT triangles."""
    mesh_albedo: np.ndarray
    """(V, 3) uint8 GT vertex albedo."""
    meta: dict = field(default_factory=dict)


@dataclass
class EvalSettings:
    """Knobs of one evaluation run."""

    resolution: int = 256
    """Marching-cubes resolution of the reconstructions."""
    n_points: int = M.DEFAULT_POINTS
    """Surface samples per mesh for Chamfer and NC."""
    n_p2s: int = M.DEFAULT_P2S_POINTS
    """Surface samples per mesh for the exact point-to-surface distances."""
    n_volume: int = M.DEFAULT_VOLUME_POINTS
    """Uniform samples for volumetric IoU."""
    icp_points: int = 20_000
    """Samples per mesh that ICP matches."""
    icp_scale: bool = True
    """Fit a uniform scale in ICP (the paper's scale ambiguity); False: rigid ICP."""
    feature_interp: str | None = None
    """Read every checkpoint's features with this interpolation ("bilinear" | "bicubic")
    instead of the one its config stores (None: as stored). Same weights either way."""
    body: str = "fit"
    """Body-prior networks: ``fit`` the body to each example's picture as ``reconstruct`` does
    (MediaPipe landmarks and mask on the 512² crop, then the fitter), or use the example's
    ``true`` body (an upper bound: a perfect fitter)."""
    residual: bool = True
    """False: switch f's SDF output off, so a body-prior network's surface is the body alone
    (the 'fitted body alone' row: what the network adds to the body)."""
    silhouette: bool = False
    """Keep the surface inside the cone of the example's mask (the matte a matted network sees),
    as ``reconstruct --silhouette`` does with the detector's matte (``MeshConfig.silhouette``)."""
    matte: str = "true"
    """The matte a matted network sees its input through (and the silhouette bound and the photo
    albedo use): the example's ``true`` mask, or the ``detector``'s, MediaPipe's segmentation
    of the picture as ``reconstruct`` gets it from a photo (soft, with its misses: hands, feet,
    dark legs in a dark scene). The scores are always against the true meshes and images."""
    albedo: str = "network"
    """Which albedo the A (and S) renders score: ``network`` (the network's own, comparable with
    the paper and every earlier row) or ``photo`` (what ``reconstruct`` writes by default: the
    seen side de-lit from the example's picture, :mod:`phorhum_cli.texture.photo_albedo`, with
    the example's mask as the matte)."""


# ------------------------------------------------------------------------------- test sets
def list_examples(data_dir: str | Path) -> list[Path]:
    """The example files of a synth dataset folder, sorted; raises DatasetError if it is none."""
    d = Path(data_dir)
    if not d.exists():
        raise DatasetError(f"dataset folder {d} does not exist; pass --data with a folder written by `phorhum synth`")
    if not d.is_dir():
        raise DatasetError(f"--data {d} is not a folder; pass a folder written by `phorhum synth` (or use --scan for a mesh)")
    if not (d / "dataset.json").exists():
        raise DatasetError(f"{d} is not a phorhum dataset (no dataset.json); create one with `phorhum synth`")
    files = sorted(Path(p) for p in glob.glob(str(d / "shard-*" / "ex-*.npz")))
    if not files:
        raise DatasetError(f"dataset {d} has no examples (no shard-*/ex-*.npz); re-run `phorhum synth`")
    return files


def load_example(path: str | Path) -> Example:
    """Read one synth example (.npz); raises DatasetError naming a missing or broken file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arr = {k: z[k] for k in z.files}
    except Exception as exc:  # zipfile/np errors of every kind mean the same to the user
        raise DatasetError(f"example {path} cannot be read ({type(exc).__name__}); re-run `phorhum synth`") from None
    need = ("image", "albedo_front", "normal_front", "mask", "mesh_vertices", "mesh_faces")
    missing = [k for k in need if k not in arr]
    if missing:
        raise DatasetError(f"example {path} lacks {', '.join(missing)}; it is not a phorhum synth example")
    meta = {}
    if "meta" in arr:
        try:
            meta = json.loads(str(arr["meta"]))
        except json.JSONDecodeError:
            meta = {}
    v = arr["mesh_vertices"].astype(np.float32)
    alb = arr.get("mesh_albedo")
    if alb is None:
        alb = np.full((len(v), 3), 128, np.uint8)
    return Example(name=path.stem if "name" not in meta else str(meta["name"]),
                   image=arr["image"].astype(np.uint8), albedo_front=arr["albedo_front"].astype(np.uint8),
                   normal_front=arr["normal_front"].astype(np.float32), mask=arr["mask"] > 0,
                   vertices=v, faces=arr["mesh_faces"].astype(np.int64), mesh_albedo=alb.astype(np.uint8),
                   meta=meta)


# ------------------------------------------------------------------------------- one example
def _mesh(vertices: np.ndarray, faces: np.ndarray):
    import trimesh

    return trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)


def _render(vertices, faces, normals, albedo, shaded, size):
    """Render normals colours, albedo and shaded colour in one pass: name -> (H, W, 3), mask."""
    from ..render.mesh_render import normals_to_rgb, render_mesh

    stacked = np.concatenate([normals_to_rgb(normals), albedo, shaded], axis=1).astype(np.float32)
    img, mask = render_mesh(vertices, faces, stacked, size, size)
    img[~mask] = 0.0
    return {"normals": img[..., 0:3], "albedo": img[..., 3:6], "shaded": img[..., 6:9]}, mask


def _gt_front(ex: Example) -> dict[str, np.ndarray]:
    m = ex.mask[..., None]
    return {"normals": np.clip((ex.normal_front + 1.0) * 0.5, 0, 1) * m,
            "albedo": ex.albedo_front.astype(np.float32) / 255.0 * m,
            "shaded": ex.image.astype(np.float32) / 255.0 * m}


def _resize(img: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if img.shape[0] == size and img.shape[1] == size:
        return img
    interp = cv2.INTER_NEAREST if img.dtype == bool else cv2.INTER_AREA
    out = cv2.resize(img.astype(np.uint8) if img.dtype == bool else img, (size, size), interpolation=interp)
    return out.astype(bool) if img.dtype == bool else out


def _image_scores(prefix: str, gt: dict, rec: dict, mask: np.ndarray, keys: Iterable[str]) -> dict:
    out = {}
    for k in keys:
        for name, val in M.image_metrics(gt[k], rec[k], mask).items():
            out[f"{prefix}{k}_{name}"] = val
    return out


def front_overlap_scores(gt: dict, rec: dict, gt_mask: np.ndarray, rec_mask: np.ndarray) -> dict:
    """How much of the front image scores is the silhouettes' overlap: gt / rec front images
    (name -> (R, R, 3)) and their (R, R) bool masks -> ``front_mask_iou`` (2D IoU of the masks),
    ``front_missed`` / ``front_extra`` (true-mask pixels the reconstruction misses, its pixels
    outside the true mask, both as shares of the true mask) and ``{normals,shaded,albedo}_psnr_both``
    (PSNR inside the intersection: the colours where both are seen).

    Why: the image metrics are taken inside the union of the masks, where a pixel only one side
    covers compares a colour with black; a silhouette one pixel off all round at 256² is ~10 % of
    a person's pixels, which weighs more in the union PSNR than the colours do."""
    g, r = np.asarray(gt_mask, bool), np.asarray(rec_mask, bool)
    n = max(int(g.sum()), 1)
    union = int((g | r).sum())
    out = {"front_mask_iou": float((g & r).sum() / union) if union else 0.0,
           "front_missed": float((g & ~r).sum() / n), "front_extra": float((r & ~g).sum() / n)}
    both = g & r
    for k in IMAGE_KEYS:
        out[f"{k}_psnr_both"] = M.psnr(gt[k], rec[k], both) if both.any() else math.nan
    return out


def example_body(ex: Example, how: str = "fit", device="cpu", silhouette: np.ndarray | None = None):
    """The BodySDF a body-prior network reconstructs ``ex`` around: fitted to its picture like a
    photo's (``fit``) or its true body (``true``), depth-normalised either way. ``silhouette``:
    (R, R) matte the fit uses instead of the landmark model's own (the detector's, as a photo's
    full-height person is fitted: ``detect.crop.CropResult.landmark_crop``)."""
    import cv2

    from ..body.field import body_sdf
    from ..body.model import get_body
    from ..body.params import body_of_example
    from ..body.photo import fit_crop

    body = get_body(device)
    if how == "true":
        return body_sdf(body, body_of_example(ex.meta))
    if how != "fit":
        raise ConfigError(f"body {how!r} must be 'fit' or 'true'")
    img = cv2.resize(ex.image, (512, 512), interpolation=cv2.INTER_LINEAR)
    fit, _, _ = fit_crop(body, img, silhouette, ex.name)
    return body_sdf(body, fit.params)


MATTES = ("true", "detector")
"""Values of ``EvalSettings.matte``."""


def example_matte(ex: Example, how: str = "true") -> np.ndarray:
    """(R, R) float32 in [0, 1]: the example's true mask, or (``detector``) MediaPipe's soft
    segmentation of its picture, found as ``reconstruct`` finds a photo's (the picture scaled to
    512² first, as the body fit sees it); all zeros where the detector finds nobody."""
    if how == "true":
        return ex.mask.astype(np.float32)
    if how != "detector":
        raise ConfigError(f"matte {how!r} must be one of {', '.join(MATTES)}")
    from ..detect.people import detector_matte

    matte = detector_matte(ex.image)
    if matte is None:
        log.warning("%s: the detector finds nobody; its matte is empty", ex.name)
        return np.zeros(ex.image.shape[:2], np.float32)
    return matte


def evaluate_example(model, ex: Example, settings: EvalSettings, device="cpu",
                     progress: ProgressFn | None = None, reconstruct=None) -> tuple[dict, dict]:
    """Reconstruct and score one example.

    Returns (row: metric name -> float | None, pictures: name -> (R, R, 3) float images).
    ``reconstruct`` replaces :func:`phorhum_cli.pipeline.reconstruct_image` (tests, scans).
    """
    from ..pipeline import reconstruct_image
    from ..render.mesh_render import turn_around

    R = ex.image.shape[0]
    run = reconstruct or reconstruct_image
    # The model's input convention: a matted model sees the person on white, as reconstruct
    # gives it from the detector's segmentation; here the ground-truth mask does that, or the
    # detector's own (settings.matte).
    net_in = ex.image
    kw = {}
    matte = example_matte(ex, settings.matte)
    if getattr(getattr(model, "cfg", None), "input_matte", False):
        if settings.matte == "true":
            net_in = np.where(ex.mask.astype(bool)[..., None], ex.image, np.uint8(255))
        else:  # soft alpha over white, as detect's crop_from_person mattes a photo
            a = matte[..., None]
            net_in = (ex.image * a + 255.0 * (1.0 - a)).astype(np.uint8)
        if settings.silhouette:
            kw["silhouette"] = matte
    fallback = False
    if getattr(getattr(model, "cfg", None), "prior", "ellipsoid") == "body":
        from ..errors import NoPersonError

        try:
            kw["body"] = example_body(ex, settings.body, device,
                                      matte if settings.matte == "detector" and matte.max() > 0.5 else None)
        except NoPersonError as exc:
            # what reconstruct does when no body can be fitted: the body-free network
            from ..io.checkpoints import BODY_FREE_WEIGHTS, load_model

            log.warning("%s: %s; scored with the body-free network %s", ex.name, exc, BODY_FREE_WEIGHTS.name)
            model = load_model(BODY_FREE_WEIGHTS, device)
            fallback = True
    model_field = getattr(model, "field", None)
    if model_field is not None:
        model_field.residual_scale = 1.0 if settings.residual else 0.0
    if fallback and not getattr(model.cfg, "input_matte", False):  # the fallback saw no matte
        kw.pop("silhouette", None)
    rec = run(model, net_in, MeshConfig(resolution=settings.resolution, silhouette=settings.silhouette), device, **kw)
    if settings.albedo == "photo" and len(rec.faces):
        from ..texture.photo_albedo import attach_photo_albedo

        body = kw.get("body")
        attach_photo_albedo(rec, ex.image, None, matte, "photo", forward=getattr(body, "forward", None),
                            body_canonical=None if body is None else body.rest_coordinates(rec.vertices))
    gt_mesh = _mesh(ex.vertices, ex.faces)
    gt_normals = np.asarray(gt_mesh.vertex_normals, np.float32)
    gt_alb = ex.mesh_albedo.astype(np.float32) / 255.0
    center = (gt_mesh.bounds[0] + gt_mesh.bounds[1]) / 2.0
    flip = np.array([-1.0, 1.0, -1.0], np.float32)  # normals turn with the mesh

    row: dict[str, float | None] = {"example": ex.name, "vertices": int(len(rec.vertices)),
                                    "faces": int(len(rec.faces)), "body_fallback": int(fallback)}
    gt_front = _gt_front(ex)
    gt_back, gt_back_mask = _render(turn_around(ex.vertices, center), ex.faces, gt_normals * flip,
                                    gt_alb, gt_alb, R)
    if len(rec.faces):
        rec_front, rec_mask = _render(rec.vertices, rec.faces, rec.normals, rec.albedo, rec.shaded, R)
        rec_back, rec_back_mask = _render(turn_around(rec.vertices, center), rec.faces, rec.normals * flip,
                                          rec.albedo, rec.shaded, R)
    else:
        blank = {k: np.zeros((R, R, 3), np.float32) for k in IMAGE_KEYS}
        rec_front, rec_back = blank, blank
        rec_mask = rec_back_mask = np.zeros((R, R), bool)
    row.update(_image_scores("", gt_front, rec_front, ex.mask | rec_mask, IMAGE_KEYS))
    row.update(front_overlap_scores(gt_front, rec_front, ex.mask.astype(bool), rec_mask))
    # the ceiling of the front albedo score: the true mesh's own vertex albedo rendered the same
    # way (a vertex colour per ~1 cm cannot carry a print's detail)
    gt_self, gt_self_mask = _render(ex.vertices, ex.faces, gt_normals, gt_alb, gt_alb, R)
    row["albedo_psnr_true_vertex"] = M.psnr(gt_front["albedo"], gt_self["albedo"], ex.mask.astype(bool) | gt_self_mask)
    row.update(_image_scores("back_", gt_back, rec_back, gt_back_mask | rec_back_mask, ("normals", "albedo")))
    row.update(roughness_scores(rec_front["normals"] * 2.0 - 1.0, ex.normal_front, ex.mask & rec_mask))

    if len(rec.faces):
        rec_mesh = _mesh(rec.vertices, rec.faces)
        src, _ = M.sample_surface(rec_mesh, settings.icp_points, seed=10)
        dst, _ = M.sample_surface(gt_mesh, settings.icp_points, seed=11)
        sim = icp_similarity(src, dst, with_scale=settings.icp_scale)
        aligned = _mesh(sim.apply(rec_mesh.vertices), rec.faces)
        g = M.geometry_metrics(aligned, gt_mesh, settings.n_points, settings.n_p2s, settings.n_volume)
        row.update({"ch": 1e3 * g.chamfer_l2, "iou": g.iou, "nc": g.normal_consistency,
                    "chamfer_l1_cm": g.chamfer_l1_cm, "p2s_rec_to_gt_cm": g.p2s_rec_to_gt_cm,
                    "p2s_gt_to_rec_cm": g.p2s_gt_to_rec_cm, "icp_scale": sim.scale})
    else:
        row.update({k: math.nan for k in ("ch", "iou", "nc", "chamfer_l1_cm", "p2s_rec_to_gt_cm",
                                          "p2s_gt_to_rec_cm", "icp_scale")})
        row["iou"] = 0.0
    pictures = {"input": net_in.astype(np.float32) / 255.0}
    for k in IMAGE_KEYS:
        pictures[f"gt_front_{k}"] = gt_front[k]
        pictures[f"rec_front_{k}"] = rec_front[k]
        pictures[f"rec_back_{k}"] = rec_back[k]
        pictures[f"gt_back_{k}"] = gt_back[k] if k != "shaded" else np.zeros_like(gt_back[k])
    return row, pictures


def side_by_side(pictures: dict[str, np.ndarray]) -> np.ndarray:
    """One picture: row 1 input | GT/rec normals | GT/rec albedo | GT/rec shaded (front);
    row 2 the same for the back (no input, no GT shaded back). (2R, 7R, 3) float."""
    R = pictures["input"].shape[0]
    blank = np.ones((R, R, 3), np.float32)
    rows = []
    for side in ("front", "back"):
        cells = [pictures["input"] if side == "front" else blank]
        for k in IMAGE_KEYS:
            gt = pictures[f"gt_{side}_{k}"]
            cells += [blank if (side == "back" and k == "shaded") else gt, pictures[f"rec_{side}_{k}"]]
        rows.append(np.concatenate(cells, axis=1))
    return np.concatenate(rows, axis=0)


def roughness_scores(pred_normals: np.ndarray, true_normals: np.ndarray, mask: np.ndarray) -> dict:
    """{'roughness_pred_deg', 'roughness_true_deg', 'roughness_ratio'} of two (R, R, 3) normal
    maps (any length, decoded from colours or not) over the same (R, R) bool ``mask``."""
    pred = M.normal_roughness(pred_normals, mask)
    true = M.normal_roughness(true_normals, mask)
    return {"roughness_pred_deg": pred, "roughness_true_deg": true,
            "roughness_ratio": M.roughness_ratio(pred, true)}


# ------------------------------------------------------------------------------- a whole run
def mean_row(rows: list[dict]) -> dict:
    """Mean of every numeric metric over rows (NaN and None skipped; all-None stays None).

    Except ``roughness_ratio``: the ratio of the mean roughnesses, so that the mean row reads
    pred / true (a mean of per-example ratios would let one near-flat truth dominate).
    """
    out: dict = {"example": "mean"}
    keys = [k for k in rows[0] if k != "example"] if rows else []
    for k in keys:
        vals = [r[k] for r in rows if isinstance(r.get(k), (int, float)) and not math.isnan(r[k])]
        out[k] = float(np.mean(vals)) if vals else None
    if out.get("roughness_pred_deg") is not None and out.get("roughness_true_deg") is not None:
        out["roughness_ratio"] = M.roughness_ratio(out["roughness_pred_deg"], out["roughness_true_deg"])
    return out


def _finite(x):
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return None
    return x


def evaluate(examples: list, checkpoints: list[str | None], out_dir: str | Path, settings: EvalSettings,
             device="cpu", force: bool = False, progress: ProgressFn | None = None,
             source: str = "", load=None) -> dict:
    """Evaluate each checkpoint on ``examples`` (Example objects or .npz paths); write
    ``out_dir/results.json``, ``results.md`` and ``pictures/<ckpt>/<example>.png``.

    ``checkpoints`` may hold None (the shipped default weights). Returns the results record.
    """
    from ..io.checkpoints import load_model
    from ..io.images import check_writable_dir, save_png
    from .report import results_markdown

    out = Path(out_dir)
    if not force and ((out / "results.json").exists() or (out / "results.md").exists()):
        raise OutputError(f"{out} already holds results; pass --force to overwrite them or choose another --out")
    load = load or load_model
    models = [(c, load(c, device)) for c in checkpoints]  # fail on a bad checkpoint before any work
    if settings.feature_interp is not None:
        from ..model.phorhum import with_feature_interp

        models = [(c, with_feature_interp(m, settings.feature_interp)) for c, m in models]
    out = check_writable_dir(out)
    blocks = []
    total = len(examples) * len(models)
    done = 0
    for ci, (ckpt, model) in enumerate(models):
        tag = "default" if ckpt is None else Path(ckpt).stem
        if len(models) > 1:
            tag = f"{ci}-{tag}"
        pic_dir = out / "pictures" / tag
        pic_dir.mkdir(parents=True, exist_ok=True)
        rows = []
        for ex in examples:
            if progress:
                progress("evaluate", done, total)
            ex = ex if isinstance(ex, Example) else load_example(ex)
            row, pics = evaluate_example(model, ex, settings, device)
            name = f"{ex.name}.png"
            save_png(pic_dir / name, side_by_side(pics))
            row["picture"] = str(Path("pictures") / tag / name)
            rows.append(row)
            done += 1
            log.info("%s %s: ch %.3f iou %.3f", tag, ex.name, row.get("ch", math.nan), row.get("iou", math.nan))
        blocks.append({"checkpoint": None if ckpt is None else str(ckpt), "tag": tag,
                       "feature_interp": getattr(getattr(model, "cfg", None), "feature_interp", None),
                       "rows": rows, "mean": mean_row(rows)})
    if progress:
        progress("evaluate", total, total)
    record = {"format": RESULTS_FORMAT, "source": source,
              "settings": settings.__dict__.copy(), "lpips_available": M.lpips_available(),
              "units": {"ch": "bidirectional Chamfer-L2 (mean squared NN distance per direction, summed), x1e-3 m^2, after similarity ICP",
                        "chamfer_l1_cm": "mean of the two directional mean NN distances, cm",
                        "p2s_*_cm": "mean exact point-to-surface distance, cm",
                        "iou": "volumetric IoU", "nc": "normal consistency, mean |cos|",
                        "roughness_*_deg": "mean angle between neighbouring pixels' front normals (rendered prediction / GT map) inside the intersection of their masks, degrees",
                        "roughness_ratio": "roughness_pred_deg / roughness_true_deg (mean row: ratio of the means); 1.0 = as smooth as the truth",
                        "*_ssim / *_psnr": "inside the union of GT and reconstruction masks; PSNR in dB, data range 1",
                        "*_psnr_both": "inside the intersection of the two front masks (the colours where both are seen), dB",
                        "front_mask_iou / front_missed / front_extra": "2D IoU of the front masks; true-mask pixels the reconstruction misses and its pixels outside the true mask, as shares of the true mask",
                        "albedo_psnr_true_vertex": "the true mesh's own vertex albedo rendered and scored like albedo_psnr: its ceiling, dB",
                        "*_lpips": "null: LPIPS weights are not available locally"},
              "checkpoints": blocks}
    clean = json.loads(json.dumps(record, default=float), parse_constant=lambda c: None)
    for b in clean["checkpoints"]:
        for r in b["rows"] + [b["mean"]]:
            for k, v in r.items():
                r[k] = _finite(v)
    _write_text(out / "results.json", json.dumps(clean, indent=1))
    _write_text(out / "results.md", results_markdown(clean))
    clean["out_dir"] = str(out)
    return clean


def _write_text(path: Path, text: str) -> None:
    import os
    import tempfile

    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)
