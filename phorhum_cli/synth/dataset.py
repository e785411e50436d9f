"""Reading phorhum-synth/1 datasets.

Layout: ``DIR/dataset.json`` (format, split, seed, resolution, count, hdris, camera, ...) and
``DIR/shard-XXXX/ex-XXXXXX.npz`` with, per example (R = resolution):

  image (R,R,3) u8, albedo_front (R,R,3) u8, albedo_back (R,R,3) u8 (last hit along the ray),
  normal_front (R,R,3) f16 unit camera-frame normals (0 on background), mask (R,R) u8 0/1,
  sh9 (9,3) f32 radiance SH in the camera frame (see phorhum_cli.render.sh: image =
  albedo * shading(normal, sh9), clipped), surface_points/normals/albedo (Ns,3) f32,
  near_points (Nn,3) f32, near_inside (Nn,) u8 1=inside, near_albedo (Nn,3) f32,
  uniform_points (Nu,3) f32, uniform_inside (Nu,) u8, mesh_vertices (V,3) f32,
  mesh_faces (F,3) i32, mesh_albedo (V,3) u8 (the component faces that are not entirely inside
  another component, all components concatenated: the union surface, untrimmed at the
  intersection curves), meta 0-d str (JSON).
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from phorhum_cli.errors import DatasetError

from .config import FORMAT

ARRAY_KEYS = {
    "image": (np.uint8, 3), "albedo_front": (np.uint8, 3), "albedo_back": (np.uint8, 3),
    "normal_front": (np.float16, 3), "mask": (np.uint8, 2), "sh9": (np.float32, 2),
    "surface_points": (np.float32, 2), "surface_normals": (np.float32, 2), "surface_albedo": (np.float32, 2),
    "near_points": (np.float32, 2), "near_inside": (np.uint8, 1), "near_albedo": (np.float32, 2),
    "uniform_points": (np.float32, 2), "uniform_inside": (np.uint8, 1),
}
MESH_KEYS = ("mesh_vertices", "mesh_faces", "mesh_albedo")


def load_example(path: str | Path) -> dict:
    """Return one example: arrays as in the module docstring, ``meta`` as a dict.

    Raises DatasetError (with the path and reason) for a missing, truncated or malformed file.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise DatasetError(f"{path}: example file missing; regenerate with phorhum synth") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        raise DatasetError(f"{path}: corrupt example ({type(exc).__name__}: {exc}); delete it and rerun phorhum synth "
                           "(resume regenerates it)") from None
    for k, (dt, nd) in ARRAY_KEYS.items():
        if k not in data:
            raise DatasetError(f"{path}: corrupt example, array {k!r} missing")
        if data[k].dtype != dt or data[k].ndim != nd:
            raise DatasetError(f"{path}: corrupt example, {k} has {data[k].dtype}{data[k].shape}")
    if "meta" not in data:
        raise DatasetError(f"{path}: corrupt example, meta missing")
    try:
        data["meta"] = json.loads(str(data["meta"]))
    except ValueError:
        raise DatasetError(f"{path}: corrupt example, meta is not JSON") from None
    r = data["image"].shape[0]
    if data["image"].shape != (r, r, 3) or data["mask"].shape != (r, r) or data["sh9"].shape != (9, 3):
        raise DatasetError(f"{path}: corrupt example, inconsistent image/mask/sh9 shapes")
    return data


class _TorchDatasetBase:
    pass


try:
    import torch
    from torch.utils.data import Dataset as _TorchDataset
except ImportError:  # pragma: no cover
    _TorchDataset = _TorchDatasetBase  # type: ignore


class SynthDataset(_TorchDataset):
    """Examples of a phorhum-synth/1 folder as dicts of torch tensors.

    Images become float (3, R, R) in [0, 1] (``image``, ``albedo_front``, ``albedo_back``),
    ``normal_front`` float (3, R, R), ``mask`` float (1, R, R); points stay (N, 3) float;
    labels float (N,). Meshes are left out unless ``with_mesh`` (they vary in size); ``meta``
    is kept as a JSON string (collatable).
    """

    def __init__(self, root: str | Path, with_mesh: bool = False) -> None:
        self.root = Path(root)
        js = self.root / "dataset.json"
        try:
            self.info = json.loads(js.read_text())
        except (OSError, ValueError):
            raise DatasetError(f"{js}: missing or unreadable; is {self.root} a phorhum synth dataset?") from None
        if self.info.get("format") != FORMAT:
            raise DatasetError(f"{js}: format {self.info.get('format')!r}, expected {FORMAT!r}")
        self.files = sorted(self.root.glob("shard-*/ex-*.npz"))
        if not self.files:
            raise DatasetError(f"{self.root}: no examples (shard-*/ex-*.npz); run phorhum synth first")
        self.with_mesh = with_mesh

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> dict:
        ex = load_example(self.files[i])
        out = {}
        for k in ("image", "albedo_front", "albedo_back"):
            out[k] = torch.from_numpy(ex[k]).permute(2, 0, 1).float() / 255.0  # (3, R, R)
        out["normal_front"] = torch.from_numpy(ex["normal_front"].astype(np.float32)).permute(2, 0, 1)
        out["mask"] = torch.from_numpy(ex["mask"]).float()[None]  # (1, R, R)
        for k in ("sh9", "surface_points", "surface_normals", "surface_albedo", "near_points", "near_albedo",
                  "uniform_points"):
            out[k] = torch.from_numpy(ex[k].astype(np.float32))
        for k in ("near_inside", "uniform_inside"):
            out[k] = torch.from_numpy(ex[k]).float()
        if self.with_mesh and "mesh_vertices" in ex:
            for k in MESH_KEYS:
                out[k] = torch.from_numpy(ex[k].astype(np.int64 if k == "mesh_faces" else np.float32))
        out["meta"] = json.dumps(ex["meta"])
        return out
