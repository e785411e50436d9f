"""Training configuration (paper §3.2, §3.4 and the supplementary hyper-parameters)."""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from ..config import check as _check
from ..errors import ConfigError


@dataclass(frozen=True)
class TrainConfig:
    """Everything the trainer needs besides the model sizes (``ModelConfig``) and the data."""

    name: str = "small"
    """Preset name this config was made from (informational)."""
    steps: int = 200_000
    """Optimiser steps in total (the paper: 500k)."""
    batch_size: int = 4
    """Examples per step and per process (the global batch is batch_size x world size)."""
    lr: float = 1e-4
    """Adam learning rate at step 0 (the paper: 1e-4)."""
    lr_decay: float = 0.9
    """Learning rate factor applied every ``lr_decay_steps`` (smoothly: lr0 * decay^(step/steps))."""
    lr_decay_steps: int = 50_000
    """Steps over which the learning rate shrinks by ``lr_decay`` (the paper: 50k)."""
    warmup_steps: int = 0
    """The learning rate rises linearly from lr / warmup_steps to its schedule over this many
    first steps (0: none). For a run that starts from trained weights (``--init``) with Adam's
    moments at zero: every run restarted that way so far scored worse 300 steps in than where it
    started (README "Training"), and Adam's first steps move every weight by ~lr whatever its
    gradient."""
    seed: int = 0
    """Seed of the initial weights, the data order, and every per-example random draw."""
    train_only: str = ""
    """Comma-separated parameter-name prefixes that train (e.g. ``shading,illum``: the shading
    network and the light encoder alone, every other weight, the geometry included, frozen as
    loaded); empty: everything trains."""

    normalise_depth: bool = True
    """Scale each example's 3D samples about the camera centre so its subject stands at
    camera.SUBJECT_DISTANCE (images unchanged; see train.data.depth_scale)."""
    body_perturb: float = 1.0
    """Body-prior models (ModelConfig.prior 'body') train on each example's true Anny body with
    fitter-like errors added (body.perturb); this multiplies their spread (0: the exact body)."""
    fitted_body_share: float = 0.0
    """Body-prior models: share of the draws that use the example's *fitted* body instead, where
    ``phorhum fit-dataset`` stored a converged one (``ex-*.fit.json``: the fitter run on the
    example's own picture, as ``reconstruct`` runs it on a photo), so the network also learns the
    fitter's real, picture-dependent errors. Examples without a fit keep the perturbed true body."""
    detector_matte_share: float = 0.0
    """Matted models: share of the draws whose input is matted with MediaPipe's soft matte of the
    example's picture (``phorhum fit-dataset --mattes``: ``ex-*.matte.png``, found as
    ``reconstruct`` finds a photo's) instead of the render's exact mask, so the network also
    sees what a photo's matte does: a hand or a shoe cut off, a rim of background. Examples
    without a stored matte keep the exact mask."""
    augment: float = 0.0
    """Probability that an example's network input is degraded the way real photos differ from
    the renders (train.data.augment_input: soft / eroded / dilated matte edge, blur, sensor
    noise, JPEG, a mild colour cast). Only the input changes; every target stays exact."""
    # --- supervision samples per example (paper: 512 each) -------------------------------
    n_surface: int = 512
    """Surface samples O per example (L_g, L_a1)."""
    n_near: int = 512
    """Near-surface samples per example (part of F: L_l, L_e, L_a2)."""
    n_uniform: int = 512
    """Uniform samples in the volume per example (part of F: L_l, L_e)."""

    # --- rendering losses -----------------------------------------------------------------
    patch_size: int = 16
    """Side P of the square image patches that are ray traced (the paper: 32)."""
    n_patches: int = 1
    """Patches per example."""
    max_patch_stride: int = 3
    """Patch pixel stride is drawn from 0..max (pixel step 1..max+1) (the paper: 0-3)."""
    sign_samples: int = 48
    """Equally spaced samples along a ray inside the volume for the ray sign test."""
    trace_steps: int = 24
    """Sphere tracing iterations (no gradient)."""
    trace_eps: float = 2e-3
    """|d| (m) below which a sphere-traced ray counts as converged on the surface."""
    n_shading_pixels: int = 512
    """Random foreground pixels per example for L_s (0 = skip L_s)."""

    # --- loss weights (supplementary) ------------------------------------------------------
    w_g1_start: float = 1.0
    """lambda_g1 (|d| on the surface) at step 0."""
    w_g1_end: float = 15.0
    """lambda_g1 after ``g1_ramp_steps``."""
    g1_ramp_steps: int = 100_000
    """Steps of the linear lambda_g1 ramp (the paper: 100k)."""
    w_g2: float = 1.0
    """lambda_g2: surface normal term of L_g."""
    w_e: float = 0.1
    """lambda_e: eikonal term."""
    w_l: float = 0.2
    """lambda_l: point sign BCE on near + uniform samples."""
    w_ray_sign: float = 0.2
    """Weight of the ray sign BCE (sign test vs the mask) on patch rays; shares lambda_l's role."""
    w_a1: float = 0.5
    """lambda_a1: albedo L1 on surface samples."""
    w_a2: float = 0.3
    """lambda_a2: albedo L1 on near samples (albedo of the nearest surface point)."""
    w_r: float = 1.0
    """lambda_r: L1 of traced front/back albedo vs the albedo images."""
    w_vgg: float = 1.0
    """lambda_VGG: perceptual loss on the traced patches (1 - SSIM without VGG weights)."""
    w_c: float = 1.0
    """lambda_c: L1 of traced albedo x shading vs the image."""
    w_s: float = 50.0
    """lambda_s: L1 of GT albedo x s(GT normal, l) vs the image."""

    # --- ablation switches ------------------------------------------------------------------
    use_rendering: bool = True
    """Patch ray tracing losses (L_r, L_VGG, L_c, ray sign); False = the paper's "w/o rendering"."""
    use_shading: bool = True
    """Shading losses (L_c, L_s); False = the paper's "w/o shading"."""
    render_geometry: bool = True
    """Whether the traced patches' colour terms (L_r, L_VGG, L_c) move the geometry, through
    the differentiable hit points and the normals there (the paper's way). False detaches both:
    those terms then train only what colours and shades a hit (albedo, light code, shading
    network, and the features they read), while the ray sign term still shapes the silhouette.
    Why: on a 2-core CPU (global batch 8, lr 3.5e-5) the full rendering losses pulled the
    body-conditioned field's IoU from 0.742 to 0.733-0.736 within 400 steps, and without them
    it stayed at 0.745 (small-body-s, -t, -u). With this off IoU still fell to 0.738, and with
    the ray sign term off as well it held at 0.742 (small-body-v, -w; README Training): the hit
    points are not what lowers it. Kept as a training option, default the paper's."""

    # --- bookkeeping -----------------------------------------------------------------------
    amp: str = "bf16"
    """Autocast dtype on CUDA: bf16, fp16 or off. Ignored on CPU (always fp32)."""
    checkpoint_every: int = 500
    """Write RUN/last.safetensors + RUN/state.safetensors every this many steps."""
    keep_every: int = 10
    """Also keep RUN/step-XXXXXXX.safetensors every this many checkpoints (0 = never)."""
    val_every: int = 1000
    """Write a validation render RUN/val/step-XXXXXXX.png every this many steps (0 = never)."""
    val_resolution: int = 64
    """Side (pixels) of each validation render."""
    log_every: int = 10
    """Append a row to RUN/log.csv every this many steps."""

    def __post_init__(self) -> None:
        _check(self.steps >= 1, f"steps {self.steps} must be >= 1")
        _check(self.batch_size >= 1, f"batch_size {self.batch_size} must be >= 1 (use --batch-size)")
        _check(self.lr > 0, "lr must be > 0")
        _check(0 < self.lr_decay <= 1, "lr_decay must be in (0, 1]")
        _check(self.warmup_steps >= 0, "warmup_steps must be >= 0")
        _check(self.lr_decay_steps >= 1 and self.g1_ramp_steps >= 1,
               "lr_decay_steps and g1_ramp_steps must be >= 1")
        _check(min(self.n_surface, self.n_near, self.n_uniform) >= 1,
               "n_surface, n_near and n_uniform must be >= 1")
        _check(self.patch_size >= 4, f"patch_size {self.patch_size} must be >= 4")
        _check(self.n_patches >= 1, "n_patches must be >= 1 (disable rendering with use_rendering=False)")
        _check(0 <= self.max_patch_stride <= 8, "max_patch_stride must be in 0..8")
        _check(self.sign_samples >= 2 and self.trace_steps >= 1, "sign_samples >= 2 and trace_steps >= 1")
        _check(self.trace_eps > 0, "trace_eps must be > 0")
        _check(self.n_shading_pixels >= 0, "n_shading_pixels must be >= 0")
        _check(0.0 <= self.augment <= 1.0, f"augment {self.augment} must be a probability in [0, 1]")
        _check(0.0 <= self.fitted_body_share <= 1.0,
               f"fitted_body_share {self.fitted_body_share} must be a probability in [0, 1]")
        _check(0.0 <= self.detector_matte_share <= 1.0,
               f"detector_matte_share {self.detector_matte_share} must be a probability in [0, 1]")
        _check(self.amp in ("bf16", "fp16", "off"), f"amp {self.amp!r} must be bf16, fp16 or off")
        _check(self.checkpoint_every >= 1, "checkpoint_every must be >= 1 (use --checkpoint-every)")
        _check(self.keep_every >= 0 and self.val_every >= 0, "keep_every and val_every must be >= 0")
        _check(self.val_resolution >= 8 and self.log_every >= 1, "val_resolution >= 8 and log_every >= 1")

    # presets -------------------------------------------------------------------------------
    @classmethod
    def tiny(cls) -> "TrainConfig":
        """For tests: a few samples, small patches, short traces."""
        return cls(name="tiny", steps=200, batch_size=2, n_surface=128, n_near=128, n_uniform=128,
                   patch_size=8, n_patches=1, sign_samples=24, trace_steps=16, n_shading_pixels=128,
                   g1_ramp_steps=100, lr_decay_steps=1000, lr=3e-3, checkpoint_every=50,
                   keep_every=0, val_every=0, val_resolution=32, log_every=1)

    @classmethod
    def small(cls) -> "TrainConfig":
        """CPU-trainable default, matched to ModelConfig.small."""
        return cls()

    @classmethod
    def paper(cls) -> "TrainConfig":
        """The paper's schedule and sample counts (500k steps, 32 px patches, 512 samples each)."""
        return cls(name="paper", steps=500_000, batch_size=8, patch_size=32, n_patches=1,
                   sign_samples=64, trace_steps=32, n_shading_pixels=2048, checkpoint_every=2000,
                   val_every=10_000, val_resolution=128)

    @classmethod
    def preset(cls, name: str) -> "TrainConfig":
        presets = {"tiny": cls.tiny, "small": cls.small, "small-body": cls.small, "paper": cls.paper}
        if name not in presets:
            raise ConfigError(f"unknown train preset {name!r}; choose one of {', '.join(presets)}")
        return presets[name]()

    def replace(self, **changes) -> "TrainConfig":
        """A copy with ``changes`` applied (and validated)."""
        return dataclasses.replace(self, **changes)

    def g1_weight(self, step: int) -> float:
        """lambda_g1 at ``step``: linear ramp from w_g1_start to w_g1_end over g1_ramp_steps."""
        f = min(max(step / self.g1_ramp_steps, 0.0), 1.0)
        return self.w_g1_start + f * (self.w_g1_end - self.w_g1_start)

    def lr_at(self, step: int) -> float:
        """Learning rate at ``step``: lr * lr_decay^(step / lr_decay_steps), times
        (step + 1) / warmup_steps during the warm-up."""
        warm = min(1.0, (step + 1) / self.warmup_steps) if self.warmup_steps else 1.0
        return warm * self.lr * self.lr_decay ** (step / self.lr_decay_steps)

    # (de)serialisation ---------------------------------------------------------------------
    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "TrainConfig":
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"train config is not valid JSON ({exc.msg})") from None
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(raw) - names
        if unknown:
            raise ConfigError(f"train config has unknown fields {sorted(unknown)}")
        return cls(**raw)
