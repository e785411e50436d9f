"""The training loop: data, optimiser, (distributed) steps, logs, checkpoints, validation renders.

Single process: ``train(...)``. Several processes: launch the same command with ``torchrun``;
RANK / WORLD_SIZE / LOCAL_RANK select gloo (CPU) or nccl (CUDA), the model is wrapped in DDP,
every rank reads its own slice of each global batch, and rank 0 alone writes the run folder.

Run folder::

    RUN/config.json              model + train config
    RUN/last.safetensors         weights in io.checkpoints format (load_model works on it)
    RUN/state.safetensors        weights + Adam state + step + RNG states (--resume)
    RUN/step-XXXXXXX.safetensors kept weights every keep_every checkpoints
    RUN/log.csv                  every loss term, lr, k, sec/step
    RUN/val/step-XXXXXXX.png     validation renders
"""
from __future__ import annotations

import csv
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..config import ModelConfig
from ..errors import ConfigError, OutputError
from ..io.checkpoints import load_model, save_model
from .config import TrainConfig
from .data import StepBatchSampler, SynthTrainDataset, collate, load_val_example
from .objective import PhorhumObjective
from .state import load_state, save_state

log = logging.getLogger(__name__)

TrainProgress = Callable[[int, int, dict[str, float]], None]
"""Progress callback: (steps done, total steps, latest loss terms)."""

LOG_FIELDS = ["step", "total", "g", "l", "e", "a", "ray_sign", "r", "vgg", "c", "s", "acc_uniform",
              "hit_front", "lr", "k", "w_g1", "sec_per_step", "skipped"]


@dataclass
class TrainResult:
    """What ``train`` gives back."""

    last: dict[str, float]
    """The loss terms of the last step run (with ``step``)."""
    model: torch.nn.Module
    """The trained network (this rank's copy; identical on every rank)."""


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def _init_distributed(device: torch.device) -> tuple[DistInfo, torch.device]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo(), device
    import torch.distributed as dist

    info = DistInfo(int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))
    if device.type == "cuda":
        device = torch.device("cuda", info.local_rank)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return info, device


def saved_configs(out: Path) -> tuple[ModelConfig, TrainConfig] | None:
    """The (model, train) configs stored in RUN/config.json, or None if there is none."""
    path = Path(out) / "config.json"
    if not path.is_file():
        return None
    try:
        saved = json.loads(path.read_text())
        return (ModelConfig.from_json(json.dumps(saved["model"])),
                TrainConfig.from_json(json.dumps(saved["train"])))
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is corrupt ({exc}); restore it or start a new run") from None


def check_run_folder(out: Path, resume: bool) -> None:
    """Raise OutputError unless ``out`` can take a new run (or, with ``resume``, be continued)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file; pass a folder for the run")
    if not resume and ((out / "state.safetensors").exists() or (out / "log.csv").exists()):
        raise OutputError(f"run folder {out} already holds a run; pass --resume to continue it "
                          "or choose another --out")


def train(data: Path, out: Path, model_cfg: ModelConfig, cfg: TrainConfig, device: torch.device | str = "cpu",
          resume: bool = False, vgg_weights: Path | None = None, workers: int = 0, init: Path | None = None,
          progress: TrainProgress | None = None) -> TrainResult:
    """Train a Phorhum network on the dataset folder ``data``, writing the run folder ``out``."""
    out = Path(out)
    device = torch.device(device)
    dist_info, device = _init_distributed(device)
    state_path = out / "state.safetensors"
    if resume and state_path.exists():
        saved = saved_configs(out)
        if saved is not None and saved[0] != model_cfg:
            raise ConfigError(f"--resume: {out} was trained with model preset {saved[0].name!r}; "
                              "pass the same --config (or use saved_configs(RUN))")

    # Same seed on every rank: identical initial weights (DDP also broadcasts rank 0's).
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    from ..model.phorhum import build_model

    if init is not None:
        model = load_model(init)
        if model.cfg != model_cfg:
            import dataclasses

            from ..model.phorhum import grow_from

            # The prior and its bounds may change (same tensors or grown ones), nothing else.
            may_change = ("name", "prior", "body_pe_freqs", "body_residual", "body_carve", "body_residual_arms",
                          "body_residual_arms_back")
            differ = [f.name for f in dataclasses.fields(model_cfg)
                      if f.name not in may_change and getattr(model.cfg, f.name) != getattr(model_cfg, f.name)]
            if differ:
                raise ConfigError(f"--init {init} has model preset {model.cfg.name!r}, the run uses "
                                  f"{model_cfg.name!r} and differs in {', '.join(differ)}; only the prior and "
                                  "its bounds may change: pass a matching --config and drop the other --model-set")
            old = model
            model = build_model(model_cfg)
            grown = grow_from(model, old.state_dict())
            log.info("--init %s: %s -> %s, grew %s", init, old.cfg.name, model_cfg.name, ", ".join(grown))
        model.train()
    else:
        model = build_model(model_cfg)
    model.to(device)

    perceptual = None  # (the weights, --init and --vgg-weights, are read before the run folder is made)
    if vgg_weights is not None and cfg.use_rendering and cfg.w_vgg > 0:
        from .losses import VGGLoss

        perceptual = VGGLoss(Path(vgg_weights)).to(device)
    if dist_info.main:
        check_run_folder(out, resume)
        from .data import list_examples

        list_examples(data)  # a folder that is no dataset is refused before the run folder is made
        out.mkdir(parents=True, exist_ok=True)
        # atomically: with --resume the other ranks read this file while rank 0 rewrites it
        # (a plain write_text let rank 1 read it empty: "config.json is corrupt")
        import os

        from ..io.atomic import mkstemp

        fd, tmp = mkstemp(prefix=".config.", suffix=".json", dir=out)
        with os.fdopen(fd, "w") as fh:
            fh.write(json.dumps({"model": json.loads(model_cfg.to_json()), "train": json.loads(cfg.to_json())},
                                indent=2))
        os.replace(tmp, out / "config.json")

    if cfg.train_only:
        prefixes = tuple(p.strip() for p in cfg.train_only.split(",") if p.strip())
        for name, p in model.named_parameters():
            p.requires_grad_(name.startswith(prefixes))
        n_train = sum(p.numel() for p in model.parameters() if p.requires_grad)
        if n_train == 0:
            raise ConfigError(f"train_only {cfg.train_only!r} matches no parameter of {model_cfg.name!r}; "
                              "give parameter-name prefixes such as shading,illum")
        if dist_info.main:
            log.info("train_only %s: %d of %d parameters train", cfg.train_only, n_train, sum(p.numel() for p in model.parameters()))
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr)
    start = 0
    if resume and state_path.exists():
        start, _ = load_state(state_path, model, opt)
        log.info("resumed %s at step %d", out, start)
    elif resume:
        log.warning("--resume: %s has no state.safetensors yet; starting at step 0", out)

    if dist_info.main and cfg.use_rendering and cfg.w_vgg > 0:
        log.info("perceptual loss: %s", f"VGG16 from {vgg_weights}" if perceptual is not None
                 else "1 - SSIM (no --vgg-weights given)")

    amp = None
    if device.type == "cuda" and cfg.amp != "off":
        amp = torch.bfloat16 if cfg.amp == "bf16" and torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda") if amp == torch.float16 else None

    objective: torch.nn.Module = PhorhumObjective(model, cfg, perceptual, amp)
    if dist_info.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        objective = DDP(objective, device_ids=[device.index] if device.type == "cuda" else None,
                        find_unused_parameters=not (cfg.use_rendering and cfg.use_shading))

    dataset = SynthTrainDataset(data, cfg, model_cfg.image_size, matte=model_cfg.input_matte,
                                bodies=model_cfg.prior == "body")
    sampler = StepBatchSampler(len(dataset), cfg.batch_size, start, cfg.steps, cfg.seed,
                               dist_info.rank, dist_info.world)
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler, collate_fn=collate,
                                         num_workers=workers, pin_memory=device.type == "cuda",
                                         persistent_workers=False,
                                         # own generator: the loader's worker seeds must not
                                         # advance the global RNG that checkpoints restore
                                         generator=torch.Generator().manual_seed(cfg.seed + start))

    logger = _RunLog(out, start, dist_info.main)
    val_ex = load_val_example(data, model_cfg.image_size, matte=model_cfg.input_matte) if dist_info.main and cfg.val_every else None
    last: dict[str, float] = {"step": float(start)}
    n_ckpt = start // cfg.checkpoint_every
    t_last = time.perf_counter()
    skipped = 0  # corrupt examples met since the last log row
    try:
        for i, batch in enumerate(loader):
            step = start + i
            batch = {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}
            lr = cfg.lr_at(step)
            for g in opt.param_groups:
                g["lr"] = lr
            w_g1 = cfg.g1_weight(step)
            loss, terms = objective(batch, w_g1)
            opt.zero_grad(set_to_none=True)
            if scaler is not None:
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
            else:
                loss.backward()
                opt.step()
            done = step + 1
            now = time.perf_counter()
            row = {k: float(v) for k, v in terms.items()}
            skipped += int(batch["skipped"])
            row.update(step=done, lr=lr, k=float(model.sharpness.detach()), w_g1=w_g1,
                       sec_per_step=now - t_last, skipped=skipped)
            t_last = now
            last = row
            if not np.isfinite(row["total"]):
                raise ConfigError(f"loss became {row['total']} at step {done}; lower the learning rate "
                                  "(or use --config with amp off) and --resume from the last checkpoint")
            if dist_info.main:
                if done % cfg.log_every == 0 or done == cfg.steps:
                    logger.write(row)
                    skipped = 0
                if done % cfg.checkpoint_every == 0 or done == cfg.steps:
                    n_ckpt += 1
                    _checkpoint(out, model, opt, done, cfg, model_cfg,
                                keep=cfg.keep_every > 0 and n_ckpt % cfg.keep_every == 0)
                if val_ex is not None and done % cfg.val_every == 0:
                    write_validation(model, val_ex, out / "val" / f"step-{done:07d}.png", cfg, device)
            if progress is not None:
                progress(done, cfg.steps, row)
    finally:
        logger.close()
        if dist_info.world > 1:
            import torch.distributed as dist

            dist.barrier()
    return TrainResult(last, model)


def _checkpoint(out: Path, model, opt, step: int, cfg: TrainConfig, model_cfg: ModelConfig, keep: bool) -> None:
    extra = {"step": str(step), "train_config": cfg.to_json()}
    # state first: if killed between the two writes, resume still pairs weights and moments.
    save_state(out / "state.safetensors", model, opt, step, extra)
    save_model(model, out / "last.safetensors", extra=extra)
    if keep:
        save_model(model, out / f"step-{step:07d}.safetensors", extra=extra)
    log.info("checkpoint at step %d", step)


class _RunLog:
    """log.csv (and TensorBoard when installed), rank 0 only. On resume, rows past the resumed
    step (written after the last checkpoint) are dropped so the CSV matches the weights."""

    def __init__(self, out: Path, start: int, active: bool) -> None:
        self.active = active
        self.tb = None
        if not active:
            return
        path = out / "log.csv"
        rows = []
        if start > 0 and path.exists():
            with open(path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if r.get("step") and float(r["step"]) <= start]
        self.fh = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.fh, fieldnames=LOG_FIELDS, extrasaction="ignore")
        self.writer.writeheader()
        self.writer.writerows(rows)
        self.fh.flush()
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(out / "tb"))
        except ImportError:
            pass

    def write(self, row: dict[str, float]) -> None:
        if not self.active:
            return
        self.writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        self.fh.flush()
        if self.tb is not None:
            for k, v in row.items():
                if k != "step":
                    self.tb.add_scalar(k, v, int(row["step"]))

    def close(self) -> None:
        if self.active:
            self.fh.close()
            if self.tb is not None:
                self.tb.close()


@torch.no_grad()
def write_validation(model, ex: dict[str, np.ndarray], path: Path, cfg: TrainConfig, device) -> None:
    """PNG: top row input, traced front/back albedo and normals; bottom row the ground truth."""
    from PIL import Image

    from ..render.sphere_trace import render_views

    was_training = model.training
    model.eval()
    S = cfg.val_resolution
    img = torch.from_numpy(ex["image_in"]).float().permute(2, 0, 1)[None].to(device) / 255.0
    enc = model.encode(img)
    if model.cfg.prior == "body":  # the example's true body, depth-normalised like its samples
        import json

        from ..body.field import body_sdf
        from ..body.model import get_body
        from ..body.params import body_of_example

        if "meta" not in ex:
            return
        enc.body = [body_sdf(get_body(), body_of_example(json.loads(ex["meta"])))]
    views = render_views(model, enc, S, S, n_sign=cfg.sign_samples, n_steps=cfg.trace_steps, eps=cfg.trace_eps)
    model.train(was_training)

    def u8(a: np.ndarray) -> np.ndarray:
        return np.clip(a * 255.0 + 0.5, 0, 255).astype(np.uint8)

    def fit(a: np.ndarray) -> np.ndarray:
        return np.asarray(Image.fromarray(a).resize((S, S), Image.BILINEAR))

    def nrm(n: np.ndarray, m: np.ndarray) -> np.ndarray:
        return u8(np.where(m[..., None], n * 0.5 + 0.5, 0.0))

    top = [fit(ex["image"]), u8(views["albedo_front"][0].cpu().numpy()), u8(views["albedo_back"][0].cpu().numpy()),
           nrm(views["normal_front"][0].cpu().numpy(), views["mask_front"][0].cpu().numpy()),
           nrm(views["normal_back"][0].cpu().numpy(), views["mask_back"][0].cpu().numpy())]
    gt_n = ex["normal_front"].astype(np.float32)
    gt_m = ex["mask"].astype(bool)
    bottom = [fit(ex["image"]), fit(ex["albedo_front"]), fit(ex["albedo_back"]), fit(nrm(gt_n, gt_m)),
              fit(u8(np.repeat(gt_m[..., None].astype(np.float32), 3, -1)))]
    grid = np.concatenate([np.concatenate(top, 1), np.concatenate(bottom, 1)], 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    Image.fromarray(grid).save(tmp)
    os.replace(tmp, path)
