"""Reconstruction metrics of the paper's Table 2: 3D (Chamfer, P2S, NC, IoU) and image (SSIM, PSNR, LPIPS).

Units and conventions, as implemented (meshes are in metres, camera frame):

* **Chamfer-L2** (the paper's "Ch.", reported x10^-3): ``mean_a d(a, B)^2 + mean_b d(b, A)^2`` in m^2,
  with ``d`` the distance to the nearest of ``n_points`` area-uniform surface samples of the other
  mesh (the pytorch3d ``chamfer_distance`` convention: squared distances, mean per direction, sum
  of the two directions). A value of 1.0 in the table is 1e-3 m^2. Sampling leaves a floor: a
  person-sized surface (~2 m^2) against itself scores ~1e-5 m^2 (0.01 in the table) at N = 100k.
* **Chamfer-L1** (PIFu's convention, cm): ``100 * (mean_a d(a, B) + mean_b d(b, A)) / 2``.
* **P2S** (cm), each direction: mean exact point-to-triangle distance from ``n_p2s`` surface
  samples of one mesh to the other mesh's surface (warp BVH closest-point queries).
* **NC**: mean ``|cos|`` between the face normal at each sample and the face normal at its nearest
  sample on the other mesh, averaged over both directions (1 = identical; orientation-free).
* **IoU**: ``n_volume`` points uniform in the union of both bounding boxes; inside tests by the
  same method on both meshes (generalised winding numbers, robust to overlapping shells).
* **PSNR** (dB) and **SSIM** of float images in [0, 1] (``data_range = 1``); with a mask, PSNR uses
  the MSE over masked pixels and SSIM the mean of scikit-image's SSIM map over masked pixels.
* **Roughness** (degrees): mean angle between the unit normals of 4-neighbouring pixels (right
  and down neighbours) that both lie inside a mask: 0 for a plane, pi / (2 r) radians over the
  disc of a sphere r pixels in radius (:func:`normal_roughness`). The evaluator takes it of the rendered predicted normals and of
  the true normal image over the same pixels; their ratio is 1.0 when the prediction is as
  smooth as the truth (kinks of the feature grid push it up).
* **LPIPS**: ``None`` unless the ``lpips`` package and its AlexNet backbone weights are already on
  disk; nothing is ever downloaded.
"""
from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

log = logging.getLogger(__name__)

DEFAULT_POINTS = 100_000
"""Surface samples per mesh for Chamfer and NC."""
DEFAULT_P2S_POINTS = 10_000
"""Surface samples per mesh for the exact point-to-surface distances."""
DEFAULT_VOLUME_POINTS = 100_000
"""Uniform samples in the union bounding box for volumetric IoU."""


@dataclass
class GeometryMetrics:
    """3D metrics of one reconstruction against its ground truth (see module docstring)."""

    chamfer_l2: float
    """Bidirectional Chamfer-L2 in m^2 (multiply by 1e3 for the paper's table)."""
    chamfer_l1_cm: float
    """Mean of the two directional mean nearest-neighbour distances, cm."""
    p2s_rec_to_gt_cm: float
    """Mean distance from reconstruction surface samples to the ground-truth surface, cm."""
    p2s_gt_to_rec_cm: float
    """Mean distance from ground-truth surface samples to the reconstruction surface, cm."""
    normal_consistency: float
    """Mean |cos| of nearest-neighbour normals, both directions averaged, in [0, 1]."""
    iou: float
    """Volumetric intersection over union, in [0, 1]."""

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def sample_surface(mesh: trimesh.Trimesh, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform surface samples and their face normals: ((n, 3) float, (n, 3) float)."""
    if len(mesh.faces) == 0:
        raise ValueError("mesh has no faces")
    points, face_idx = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.asarray(points, dtype=np.float64), np.asarray(mesh.face_normals[face_idx], dtype=np.float64)


def _nn(src: np.ndarray, dst: np.ndarray, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Distances and indices of each src point's nearest dst point."""
    tree = tree if tree is not None else cKDTree(dst)
    d, i = tree.query(src, k=1, workers=-1)
    return d, i


def chamfer(points_a: np.ndarray, points_b: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Chamfer between two point sets: (L2 in units^2, L1 mean of directions, d_ab (Na,), d_ba (Nb,)).

    L2 = mean d_ab^2 + mean d_ba^2 (sum of directions); L1 = (mean d_ab + mean d_ba) / 2.
    """
    d_ab, _ = _nn(points_a, points_b)
    d_ba, _ = _nn(points_b, points_a)
    l2 = float(np.mean(d_ab ** 2) + np.mean(d_ba ** 2))
    l1 = float(0.5 * (np.mean(d_ab) + np.mean(d_ba)))
    return l2, l1, d_ab, d_ba


def normal_consistency(points_a: np.ndarray, normals_a: np.ndarray,
                       points_b: np.ndarray, normals_b: np.ndarray) -> float:
    """Mean |cos| between each sample's normal and its nearest neighbour's, averaged both ways."""
    _, i_ab = _nn(points_a, points_b)
    _, i_ba = _nn(points_b, points_a)
    c_ab = np.abs(np.sum(normals_a * normals_b[i_ab], axis=1))
    c_ba = np.abs(np.sum(normals_b * normals_a[i_ba], axis=1))
    return float(0.5 * (c_ab.mean() + c_ba.mean()))


def point_to_surface(points: np.ndarray, mesh: trimesh.Trimesh) -> np.ndarray:
    """Exact distance of each point to the surface of ``mesh``: (N, 3) -> (N,) float."""
    from ..geometry.meshquery import MeshQuery

    return MeshQuery(mesh.vertices, mesh.faces, winding=False).closest(points)[0]


def inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Inside test (N, 3) -> (N,) bool by generalised winding number (warp).

    Robust where closed components overlap (garment shells over a body: ray parity counts
    such points as outside) and for meshes with small holes. The same test is used on both
    meshes of a comparison.
    """
    from ..geometry.meshquery import MeshQuery

    return MeshQuery(mesh.vertices, mesh.faces).inside(points)


def volume_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, n: int = DEFAULT_VOLUME_POINTS,
               seed: int = 0) -> float:
    """Volumetric IoU from ``n`` uniform samples in the union of both bounding boxes."""
    lo = np.minimum(mesh_a.bounds[0], mesh_b.bounds[0])
    hi = np.maximum(mesh_a.bounds[1], mesh_b.bounds[1])
    pts = np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
    ia, ib = inside(mesh_a, pts), inside(mesh_b, pts)
    union = np.count_nonzero(ia | ib)
    if union == 0:
        return 0.0
    return float(np.count_nonzero(ia & ib) / union)


def geometry_metrics(rec: trimesh.Trimesh, gt: trimesh.Trimesh, n_points: int = DEFAULT_POINTS,
                     n_p2s: int = DEFAULT_P2S_POINTS, n_volume: int = DEFAULT_VOLUME_POINTS,
                     seed: int = 0) -> GeometryMetrics:
    """All 3D metrics of ``rec`` against ``gt`` (both in metres, already aligned)."""
    pa, na = sample_surface(rec, n_points, seed=seed)
    pb, nb = sample_surface(gt, n_points, seed=seed + 1)
    l2, l1, _, _ = chamfer(pa, pb)
    nc = normal_consistency(pa, na, pb, nb)
    k = min(n_p2s, n_points)
    p2s_ab = point_to_surface(pa[:k], gt).mean()
    p2s_ba = point_to_surface(pb[:k], rec).mean()
    iou = volume_iou(rec, gt, n=n_volume, seed=seed + 2)
    return GeometryMetrics(chamfer_l2=l2, chamfer_l1_cm=100.0 * l1, p2s_rec_to_gt_cm=100.0 * float(p2s_ab),
                           p2s_gt_to_rec_cm=100.0 * float(p2s_ba), normal_consistency=nc, iou=iou)


# ---------------------------------------------------------------------------------- images
def _check_images(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None) -> None:
    if a.shape != b.shape:
        raise ValueError(f"images differ in shape: {a.shape} vs {b.shape}")
    if mask is not None and mask.shape != a.shape[:2]:
        raise ValueError(f"mask shape {mask.shape} does not match image {a.shape[:2]}")


def psnr(gt: np.ndarray, pred: np.ndarray, mask: np.ndarray | None = None) -> float:
    """PSNR (dB) of float images (H, W[, C]) in [0, 1]; over ``mask`` (H, W) bool pixels if given."""
    _check_images(gt, pred, mask)
    err = (np.asarray(gt, np.float64) - np.asarray(pred, np.float64)) ** 2
    if mask is not None:
        if not mask.any():
            return float("nan")
        err = err[mask]
    mse = float(err.mean())
    if mse <= 0:
        return float("inf")
    return float(10.0 * np.log10(1.0 / mse))


def ssim(gt: np.ndarray, pred: np.ndarray, mask: np.ndarray | None = None) -> float:
    """SSIM of float images (H, W[, C]) in [0, 1]; mean of the SSIM map over ``mask`` if given."""
    from skimage.metrics import structural_similarity

    _check_images(gt, pred, mask)
    channel_axis = -1 if gt.ndim == 3 else None
    value, smap = structural_similarity(np.asarray(gt, np.float64), np.asarray(pred, np.float64),
                                        data_range=1.0, channel_axis=channel_axis, full=True)
    if mask is None:
        return float(value)
    if not mask.any():
        return float("nan")
    if smap.ndim == 3:
        smap = smap.mean(axis=-1)
    return float(smap[mask].mean())


_LPIPS_MODEL = None


def lpips_available() -> bool:
    """True when the lpips package and its AlexNet backbone weights are already on disk."""
    try:
        import lpips  # noqa: F401
        import torch
    except ImportError:
        return False
    hub = Path(torch.hub.get_dir()) / "checkpoints"
    return any(hub.glob("alexnet-owt-*.pth"))


def lpips_distance(gt: np.ndarray, pred: np.ndarray) -> float | None:
    """LPIPS (AlexNet) of float RGB images in [0, 1], or None when the weights are not local."""
    global _LPIPS_MODEL
    if not lpips_available():
        return None
    import lpips
    import torch

    if _LPIPS_MODEL is None:
        _LPIPS_MODEL = lpips.LPIPS(net="alex", verbose=False).eval()

    def t(x: np.ndarray) -> "torch.Tensor":
        return torch.from_numpy(np.asarray(x, np.float32)).permute(2, 0, 1)[None] * 2 - 1  # (1, 3, H, W)

    with torch.no_grad():
        return float(_LPIPS_MODEL(t(gt), t(pred)).item())


def normal_roughness(normals: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean angle (degrees) between the normals of neighbouring pixels inside ``mask``.

    normals (H, W, 3) float, any length (normalised here; zero vectors count as outside);
    mask (H, W) bool (default: every pixel with a non-zero normal). Each pixel is paired with
    its right and its lower neighbour; a pair counts when both lie inside. Angles come from
    ``atan2(|a x b|, a . b)`` in float64, accurate for the sub-degree angles of smooth surfaces.
    A sphere of radius r pixels scores pi / (2 r) radians over its disc (1 / r at its centre);
    NaN when no pair lies inside.
    """
    n = np.asarray(normals, np.float64)
    if n.ndim != 3 or n.shape[-1] != 3:
        raise ValueError(f"normals must be (H, W, 3), got {n.shape}")
    length = np.linalg.norm(n, axis=-1)  # (H, W)
    inside = length > 1e-6
    if mask is not None:
        if mask.shape != n.shape[:2]:
            raise ValueError(f"mask shape {mask.shape} does not match normals {n.shape[:2]}")
        inside &= np.asarray(mask, bool)
    n = n / np.maximum(length, 1e-12)[..., None]
    angles = []
    for a, b, ok in ((n[:, :-1], n[:, 1:], inside[:, :-1] & inside[:, 1:]),
                     (n[:-1], n[1:], inside[:-1] & inside[1:])):
        a, b = a[ok], b[ok]  # (K, 3)
        angles.append(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))
    angles = np.concatenate(angles)
    if angles.size == 0:
        return float("nan")
    return float(np.degrees(angles.mean()))


def roughness_ratio(pred_deg: float, true_deg: float) -> float:
    """pred / true roughness: 1.0 = as smooth as the truth; NaN when the truth is 0 or NaN."""
    if not (true_deg > 0) or not np.isfinite(pred_deg):
        return float("nan")
    return float(pred_deg / true_deg)


def image_metrics(gt: np.ndarray, pred: np.ndarray, mask: np.ndarray | None = None) -> dict[str, float | None]:
    """{'ssim', 'psnr', 'lpips'} of float images in [0, 1] (LPIPS on the full image, may be None)."""
    return {"ssim": ssim(gt, pred, mask), "psnr": psnr(gt, pred, mask),
            "lpips": lpips_distance(gt, pred) if gt.ndim == 3 else None}
