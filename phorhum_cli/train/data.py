"""Training data: reads a ``phorhum-synth/1`` folder and draws each example's supervision.

Every random draw of an example (which surface / near / uniform samples, patch positions and
strides, shading pixels) comes from a generator seeded by (seed, step, index), and the order
of examples from a permutation seeded by (seed, epoch). A run resumed at step s therefore
sees exactly the data it would have seen without the interruption.

An unreadable example is logged (path + reason), replaced by the next readable one, and
counted in the batch's ``skipped`` field.
"""
from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from .. import camera
from ..errors import DatasetError
from ..io.jsonfile import read_json
from .config import TrainConfig

log = logging.getLogger(__name__)

FORMAT = "phorhum-synth/1"
REQUIRED = ("image", "albedo_front", "albedo_back", "normal_front", "mask", "surface_points",
            "surface_normals", "surface_albedo", "near_points", "near_inside", "near_albedo",
            "uniform_points", "uniform_inside")


def list_examples(folder: Path) -> tuple[dict, list[Path]]:
    """(dataset.json contents, sorted example paths) of a dataset folder."""
    folder = Path(folder)
    meta_path = folder / "dataset.json"
    if not meta_path.is_file():
        raise DatasetError(f"{folder} is not a phorhum dataset (no dataset.json); make one with `phorhum synth`")
    meta = read_json(meta_path, DatasetError, "dataset record", "regenerate the dataset with `phorhum synth`")
    if not isinstance(meta, dict):
        raise DatasetError(f"{meta_path} is not a dataset record (a JSON object); regenerate the dataset")
    if meta.get("format") != FORMAT:
        raise DatasetError(f"{meta_path} has format {meta.get('format')!r}, expected {FORMAT!r}")
    paths = sorted(folder.glob("shard-*/ex-*.npz"))
    if not paths:
        raise DatasetError(f"{folder} holds no examples (shard-*/ex-*.npz); is the synth run finished?")
    return meta, paths


def _pick(rng: np.random.Generator, n_have: int, n_want: int) -> np.ndarray:
    if n_have >= n_want:
        return rng.choice(n_have, n_want, replace=False)
    return rng.integers(0, n_have, n_want)


def _resize_area(img: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if img.shape[0] == size and img.shape[1] == size:
        return img
    interp = cv2.INTER_AREA if img.shape[0] > size else cv2.INTER_LINEAR
    return cv2.resize(img, (size, size), interpolation=interp)


class SynthTrainDataset(Dataset):
    """Indexed by ``(step, example index)`` pairs; gives one example's tensors as a dict.

    Keys and shapes (R = dataset resolution, S = image_size, P = patch size, Q = n_patches):
      image (3, S, S) float [0, 1]; surface_points/normals/albedo (Ns, 3); near_points (Nn, 3),
      near_inside (Nn,), near_albedo (Nn, 3); uniform_points (Nu, 3), uniform_inside (Nu,);
      patch_uv (Q*P*P, 2) NDC; patch_mask (Q*P*P,); patch_albedo_front/back, patch_rgb (Q*P*P, 3);
      patch_valid (Q,); shade_normal/albedo/rgb (Ns_px, 3), shade_valid (); skipped () int.
    """

    def __init__(self, folder: Path, cfg: TrainConfig, image_size: int, matte: bool = False,
                 bodies: bool = False) -> None:
        self.folder = Path(folder)
        self.matte = matte
        self.bodies = bodies
        """Also give ``body``: the example's true body, perturbed (body.perturb), as a
        ``phorhum-body/1`` JSON string (for body-prior models)."""
        self.meta, self.paths = list_examples(self.folder)
        self.cfg = cfg
        self.image_size = image_size
        self._bad: set[int] = set()

    def __len__(self) -> int:
        return len(self.paths)

    def _load(self, i: int) -> dict[str, np.ndarray]:
        with np.load(self.paths[i], allow_pickle=False) as z:
            missing = [k for k in REQUIRED if k not in z.files]
            if missing:
                raise KeyError(f"missing arrays {missing}")
            out = {k: z[k] for k in REQUIRED}
            out["depth_scale"] = np.float64(depth_scale(z["meta"] if "meta" in z.files else None))
            if self.matte and self.cfg.detector_matte_share > 0:
                from ..body.dataset_fits import read_matte
                from ..errors import DatasetError

                try:
                    m = read_matte(self.paths[i], out["image"].shape[0])
                except DatasetError as exc:  # a bad sidecar costs the matte, not the example
                    log.warning("%s; matting with the exact mask", exc)
                    m = None
                if m is not None:
                    out["detector_matte"] = m
            if self.bodies:
                import json

                from ..body.params import body_of_example

                if "meta" not in z.files:
                    raise KeyError("meta (the body record) missing")
                out["body"] = body_of_example(json.loads(str(z["meta"])))
                if self.cfg.fitted_body_share > 0:
                    from ..body.dataset_fits import read_fit
                    from ..errors import DatasetError

                    try:
                        fitted = read_fit(self.paths[i])
                    except DatasetError as exc:  # a bad sidecar costs the fit, not the example
                        log.warning("%s; training on the perturbed true body", exc)
                        fitted = None
                    if fitted is not None:
                        out["fitted_body"] = fitted
            return out

    def __getitem__(self, key: tuple[int, int]) -> dict[str, torch.Tensor]:
        step, idx = key
        skipped = 0
        for attempt in range(len(self.paths)):
            i = (idx + attempt) % len(self.paths)
            if i in self._bad:
                skipped += 1
                continue
            try:
                raw = self._load(i)
                item = self._draw(raw, np.random.default_rng([self.cfg.seed, step, i]),
                                  np.random.default_rng([self.cfg.seed, step, i, 1]))
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, IndexError) as exc:
                self._bad.add(i)
                log.warning("skipping corrupt example %s: %s", self.paths[i], exc)
                skipped += 1
                continue
            item["skipped"] = torch.tensor(skipped)
            return item
        raise DatasetError(f"no readable example in {self.folder}; regenerate the dataset")

    def _draw(self, z: dict[str, np.ndarray], rng: np.random.Generator,
              aug_rng: np.random.Generator | None = None) -> dict[str, torch.Tensor]:
        """``aug_rng`` draws the input augmentation, apart from ``rng`` so that the
        supervision samples are the same with and without it."""
        cfg = self.cfg
        f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
        img = z["image"]
        R = img.shape[0]
        if img.ndim != 3 or img.shape[2] != 3 or img.shape[1] != R:
            raise ValueError(f"image has shape {img.shape}, expected (R, R, 3)")
        out: dict[str, torch.Tensor] = {}
        soft = None  # MediaPipe's matte of the picture instead of the exact mask (detector_matte_share)
        if self.matte and cfg.detector_matte_share > 0 and aug_rng is not None and "detector_matte" in z \
                and aug_rng.random() < cfg.detector_matte_share:  # drawn only with a share: other runs keep their stream
            soft = z["detector_matte"]
        if cfg.augment > 0 and aug_rng is not None and aug_rng.random() < cfg.augment:
            img = augment_input(img, z["mask"], aug_rng, matte=self.matte, soft_matte=soft)
        elif soft is not None:
            img = matte_soft(img, soft)
        elif self.matte:  # the network's input convention (ModelConfig.input_matte): white background
            img = matte_image(img, z["mask"])
        out["image"] = f32(_resize_area(img, self.image_size)).permute(2, 0, 1) / 255.0

        ds = float(z.get("depth_scale", 1.0)) if cfg.normalise_depth else 1.0
        s = _pick(rng, len(z["surface_points"]), cfg.n_surface)
        out["surface_points"] = f32(z["surface_points"][s] * ds)
        out["surface_normals"] = f32(z["surface_normals"][s])
        out["surface_albedo"] = f32(z["surface_albedo"][s])
        n = _pick(rng, len(z["near_points"]), cfg.n_near)
        out["near_points"] = f32(z["near_points"][n] * ds)
        out["near_inside"] = f32(z["near_inside"][n])
        out["near_albedo"] = f32(z["near_albedo"][n])
        u = _pick(rng, len(z["uniform_points"]), cfg.n_uniform)
        out["uniform_points"] = f32(z["uniform_points"][u] * ds)
        out["uniform_inside"] = f32(z["uniform_inside"][u])

        mask = z["mask"].astype(bool)
        rgb = z["image"].astype(np.float32) / 255.0
        alb_f = z["albedo_front"].astype(np.float32) / 255.0
        alb_b = z["albedo_back"].astype(np.float32) / 255.0
        uu, vv = camera.pixel_ndc(R, R)

        # Patches: P x P pixels with step 1..max_stride+1; background-only patches redrawn.
        P = cfg.patch_size
        rows_all, cols_all, valid = [], [], []
        for _ in range(cfg.n_patches):
            ok = False
            for _try in range(16):
                step = int(rng.integers(0, cfg.max_patch_stride + 1)) + 1
                while (P - 1) * step + 1 > R and step > 1:
                    step -= 1
                span = (P - 1) * step + 1
                if span > R:
                    raise ValueError(f"image resolution {R} is smaller than patch_size {P}")
                r0, c0 = (int(v) for v in rng.integers(0, R - span + 1, 2))
                rows = r0 + step * np.arange(P)
                cols = c0 + step * np.arange(P)
                if mask[np.ix_(rows, cols)].any():
                    ok = True
                    break
            rows_all.append(rows)
            cols_all.append(cols)
            valid.append(ok)
        ii = np.stack([np.repeat(r, P) for r in rows_all]).reshape(-1)  # (Q*P*P,)
        jj = np.stack([np.tile(c, P) for c in cols_all]).reshape(-1)
        out["patch_uv"] = f32(np.stack([uu[ii, jj], vv[ii, jj]], axis=-1))
        out["patch_mask"] = f32(mask[ii, jj])
        out["patch_albedo_front"] = f32(alb_f[ii, jj])
        out["patch_albedo_back"] = f32(alb_b[ii, jj])
        out["patch_rgb"] = f32(rgb[ii, jj])
        out["patch_valid"] = torch.tensor(valid, dtype=torch.float32)

        # Shading pixels (L_s): a random subset of the foreground.
        fg_i, fg_j = np.nonzero(mask)
        k = max(cfg.n_shading_pixels, 1)
        if len(fg_i):
            sel = _pick(rng, len(fg_i), k)
            pi, pj = fg_i[sel], fg_j[sel]
            nrm = z["normal_front"][pi, pj].astype(np.float32)
            out["shade_valid"] = torch.tensor(1.0)
        else:
            pi = pj = np.zeros(k, dtype=np.int64)
            nrm = np.zeros((k, 3), np.float32)
            nrm[:, 2] = -1.0
            out["shade_valid"] = torch.tensor(0.0)
        out["shade_normal"] = f32(nrm)
        out["shade_albedo"] = f32(alb_f[pi, pj])
        out["shade_rgb"] = f32(rgb[pi, pj])
        if "body" in z:
            import json

            from ..body.perturb import perturb_body

            # drawn only with a share, so runs without one keep their exact random stream
            use_fit = cfg.fitted_body_share > 0 and rng.random() < cfg.fitted_body_share
            if use_fit and "fitted_body" in z:
                out["body"] = json.dumps(z["fitted_body"].to_json())
            else:
                out["body"] = json.dumps(perturb_body(z["body"], rng, cfg.body_perturb).to_json())
        return out


class StepBatchSampler(Sampler):
    """Yields, for steps start..end-1, this rank's list of ``(step, example index)`` pairs.

    The global batch of a step is a contiguous slice of a (seed, epoch)-seeded permutation,
    split across ranks like ``DistributedSampler`` (rank r takes every world-th entry), so the
    sequence depends only on the step, not on where a run was resumed.
    """

    def __init__(self, n_examples: int, batch_size: int, start: int, end: int, seed: int,
                 rank: int = 0, world: int = 1) -> None:
        self.n, self.bs, self.start, self.end = n_examples, batch_size, start, end
        self.seed, self.rank, self.world = seed, rank, world
        self.per_step = batch_size * world

    def indices(self, step: int) -> list[int]:
        """Example indices this rank trains on at ``step``."""
        steps_per_epoch = max(self.n // self.per_step, 1)
        epoch, pos = divmod(step, steps_per_epoch)
        perm = np.random.default_rng([self.seed, 7919, epoch]).permutation(self.n)
        if self.n < self.per_step:  # fewer examples than a global batch: tile them
            perm = np.resize(perm, self.per_step)
            pos = 0
        glob = perm[pos * self.per_step:(pos + 1) * self.per_step]
        return [int(i) for i in glob[self.rank::self.world]]

    def __iter__(self):
        for s in range(self.start, self.end):
            yield [(s, i) for i in self.indices(s)]

    def __len__(self) -> int:
        return max(self.end - self.start, 0)


def collate(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Stack example dicts into batch tensors (B, ...); ``skipped`` summed."""
    out = {k: torch.stack([it[k] for it in items]) for k in items[0] if k not in ("skipped", "body")}
    if "body" in items[0]:
        out["body"] = [it["body"] for it in items]  # JSON strings
    out["skipped"] = torch.stack([it["skipped"] for it in items]).sum()
    return out


def depth_scale(meta) -> float:
    """Factor that moves an example's subject to the nominal distance camera.SUBJECT_DISTANCE.

    Scaling all 3D points about the camera centre leaves every pixel unchanged (perspective
    projection is scale-invariant), so the image, masks and albedo images stay valid while the
    subject's depth, otherwise ambiguous from one photo (a tall person far away looks like a
    short one nearby), becomes a function of the image. Inside/outside labels and normals are
    invariant; distances scale. Reconstructions are therefore "as if at 2.8 m" and the
    evaluation removes scale with ICP, as the paper does. 1.0 when the meta has no placement.
    """
    if meta is None:
        return 1.0
    try:
        import json

        pl = json.loads(str(meta)).get("placement") or {}
        z = float(pl["translation"][2])
    except (ValueError, KeyError, TypeError, IndexError):
        return 1.0
    return camera.SUBJECT_DISTANCE / z if z > 0.5 else 1.0


def matte_image(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 with the background (mask == 0) made white."""
    return np.where(mask.astype(bool)[..., None], image, np.uint8(255))


def matte_soft(image: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """(H, W, 3) image over white with a soft matte alpha (H, W) in [0, 1] -> uint8, as
    detect.crop blends a photo (``image * a + white * (1 - a)``)."""
    a = np.clip(np.asarray(alpha, np.float32), 0, 1)[..., None]
    return (np.asarray(image, np.float32) * a + 255.0 * (1 - a)).astype(np.uint8)


def augment_input(image: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
                  matte: bool = True, soft_matte: np.ndarray | None = None) -> np.ndarray:
    """Degrade a rendered network input the way a real photo differs from it.

    image (R, R, 3) uint8, mask (R, R) -> (R, R, 3) uint8. Renders are sharp, noise-free and
    matted with the exact mask; a photo goes through a lens, a sensor and JPEG, and is matted
    with MediaPipe's soft, imperfect mask (detect.crop blends ``image * a + white * (1 - a)``).
    Each degradation is drawn independently: the matte edge moved by -2..2 pixels of a 512
    render and feathered (sigma 0-1.5 px), Gaussian blur (sigma 0-1.2 px), sensor noise
    (sigma 0-4 levels), JPEG quality 35-95, per-channel gain 0.92-1.08 and gamma 0.9-1.1.
    The matte stays a matte (white outside), so the network's input convention holds.
    ``soft_matte`` (R, R) in [0, 1]: a detector's matte, used as it is instead of the degraded
    mask (it has a real matte's errors already).
    """
    import cv2

    R = image.shape[0]
    px = R / 512.0  # the amounts above are for a 512-pixel render
    img = image.astype(np.float32)
    if rng.random() < 0.7:
        sigma = float(rng.uniform(0.3, 1.2)) * px
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    if rng.random() < 0.6:
        gain = rng.uniform(0.92, 1.08, 3).astype(np.float32)
        gamma = float(rng.uniform(0.9, 1.1))
        img = 255.0 * np.clip(img / 255.0 * gain, 0, 1) ** gamma
    if rng.random() < 0.5:
        img = img + rng.normal(0.0, float(rng.uniform(0.5, 4.0)), img.shape).astype(np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(35, 96))])
        if ok:
            img = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    if not matte:
        return np.ascontiguousarray(img)
    if soft_matte is not None:
        return matte_soft(img, soft_matte)
    a = mask.astype(np.uint8)
    shift = int(round(float(rng.uniform(-2.0, 2.0)) * px))
    if shift:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * abs(shift) + 1, 2 * abs(shift) + 1))
        a = cv2.dilate(a, k) if shift > 0 else cv2.erode(a, k)
    a = a.astype(np.float32)
    if rng.random() < 0.7:
        a = cv2.GaussianBlur(a, (0, 0), float(rng.uniform(0.3, 1.5)) * px)
    a = np.clip(a, 0, 1)[..., None]
    return (img * a + 255.0 * (1 - a)).astype(np.uint8)


def load_val_example(folder: Path, image_size: int, matte: bool = False) -> dict[str, np.ndarray] | None:
    """The first readable example (for validation renders), or None."""
    _, paths = list_examples(folder)
    for p in paths[:8]:
        try:
            with np.load(p, allow_pickle=False) as z:
                ex = {k: z[k] for k in ("image", "albedo_front", "albedo_back", "normal_front", "mask")}
                if "meta" in z.files:
                    ex["meta"] = str(z["meta"])
            ex["image_in"] = _resize_area(matte_image(ex["image"], ex["mask"]) if matte else ex["image"], image_size)
            return ex
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            continue
    return None
