"""Frozen configuration dataclasses with named presets (``tiny``, ``small``, ``paper``).

Subsystems with many knobs keep their own config dataclass beside their code
(``synth.config.SynthConfig``, ``train.config.TrainConfig``) and follow the same rules:
frozen, one docstring per field, validated in ``__post_init__``, presets as classmethods.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

from .errors import ConfigError


def check(cond: bool, msg: str) -> None:
    """Raise ConfigError(msg) unless ``cond``: the validation step of every config's __post_init__."""
    if not cond:
        raise ConfigError(msg)


_check = check


PRIORS = ("ellipsoid", "body")
"""Modes of ``ModelConfig.prior``."""

FEATURE_INTERPS = ("bilinear", "bicubic", "bspline")
"""Modes of ``ModelConfig.feature_interp`` (see :mod:`phorhum_cli.model.sampling`)."""


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the PHORHUM network (paper §3.4)."""

    name: str = "small"
    """Preset name this config was made from (informational)."""
    image_size: int = 128
    """Square input resolution (pixels) the feature extractor G sees (the paper: 512)."""
    enc_channels: tuple[int, ...] = (32, 64, 128, 256, 256, 256)
    """Filters of each U-Net encoder layer; every layer after the first halves the resolution
    with blur-pooling."""
    dec_channels: tuple[int, ...] = (256, 256, 128, 64)
    """Filters of each U-Net decoder layer (bilinear x2 upsampling + skip concatenation)."""
    convs_per_layer: int = 1
    """3x3 convolutions in each encoder/decoder layer."""
    feature_dim: int = 64
    """Channels of the pixel-aligned feature map z_x (the paper: 256)."""
    mlp_width: int = 256
    """Width of each fully connected layer of f."""
    mlp_depth: int = 6
    """Number of hidden fully connected layers of f (the paper: 8)."""
    pe_freqs: int = 6
    """Octaves of the Fourier positional encoding gamma(x)."""
    shading_width: int = 128
    """Width of the shading network s (the paper: 256)."""
    shading_depth: int = 3
    """Hidden layers of the shading network s (the paper: 3)."""
    illum_dim: int = 16
    """Size of the illumination code l (the paper: 16)."""
    init_sharpness: float = 100.0
    """Initial value of the learnable sharpness k of sigma(k d), d in metres. 100 makes a point
    2 cm off the surface count as clearly inside/outside (sigma(2) = 0.88); with k = 20 the sign
    loss barely penalised a field that was ~0 over a metre-thick shell, and |d| on surface
    samples drove training into exactly that degenerate solution."""
    prior_axes: tuple[float, float, float] = (0.25, 0.8, 0.18)
    """Semi-axes (m) of an upright ellipsoid around the volume centre that the SDF starts as
    and that the MLP learns a residual to (geometric initialisation): roughly the mean person,
    so the first sphere traces, sign and eikonal terms are meaningful from step 0."""
    feature_interp: str = "bspline"
    """How the pixel-aligned features z_x = b(G(I), pi(x)) are read from G's feature map
    (:mod:`phorhum_cli.model.sampling`): ``bilinear`` (the paper's b), ``bicubic`` (Keys) or
    ``bspline`` (uniform cubic B-spline, C2). Bilinear makes dz/dx, hence the SDF's gradient,
    jump at every row and column of feature texels (64² for ``small``: cells of ~3.5 cm on a
    person), a square grid in the normals and bumps in the meshes; bicubic is C1 but rings
    (stripes at the texel pitch); the B-spline has neither and, on the shipped weights, raised
    NC and IoU (README, "The network"). Same parameters for all three, so a checkpoint can be
    read with another (:func:`phorhum_cli.model.phorhum.with_feature_interp`). Checkpoints
    saved before this field existed get their preset's value (see ``from_json``)."""
    prior: str = "ellipsoid"
    """What the MLP's SDF output is a residual to. ``ellipsoid``: the analytic prior_axes
    ellipsoid (body-free, the paper's method). ``body``: the signed distance to the Anny body
    fitted to the photo (``phorhum fit``); f then also sees body features at x (that distance,
    the body normal at the nearest body point, and that point's position on the rest-pose
    body, :mod:`phorhum_cli.body.field`) and only has to learn clothing and hair around it."""
    body_pe_freqs: int = 4
    """Octaves of the Fourier encoding of the rest-pose body coordinates (prior ``body``)."""
    body_residual: float = 0.2
    """Prior ``body``: bound (m) of f's SDF residual, r * tanh(f / r). Clothing and hair lie
    within ~20 cm of the body; the bound keeps every point farther than that outside (no
    floaters behind or beside the person, whatever f does far from its training samples)."""
    body_carve: float = 0.0
    """Prior ``body``: bound (m) of how far f may carve *into* the fitted body (f > 0);
    0: the same bound as ``body_residual``. See :func:`phorhum_cli.model.fields.bound_residual`."""
    body_residual_arms: float = 0.0
    """Prior ``body``: the growth bound (m) where the nearest body point is on an arm
    (:func:`phorhum_cli.model.fields.arm_weight` of its rest-pose coordinates), blended into
    ``body_residual`` elsewhere; 0: ``body_residual`` everywhere. Sleeves lie within a few cm of
    the arm, while a skirt's hem may stand 20 cm off the legs: one bound for both let the
    network grow the forearms of a photo into deep slabs that the photo's silhouette cannot
    remove (they stand out toward and away from the camera)."""
    body_residual_arms_back: bool = False
    """Prior ``body``, with ``body_residual_arms``: apply the arms' bound only where the nearest
    body point faces away from the camera (:func:`phorhum_cli.model.fields.back_weight`), so the
    fin grown behind a forearm goes while a hand reaching toward the camera, or an object held in
    front of the body or beside it, keeps the full ``body_residual``."""
    body_blend: float = 0.0
    """Prior ``body``: where a point is within this many metres as near to a second body part as
    to its nearest (under an arm, between the legs), f is evaluated with the body features of
    both parts' nearest points and blended (half and half where they are equally near, the
    nearest part's alone from this margin on), so the SDF does not jump where the nearest body
    point jumps from one part to the other (:meth:`phorhum_cli.body.field.BodySDF.features_pair`,
    :meth:`phorhum_cli.model.phorhum.Phorhum._query_blended`; the normals are the two fields'
    normals blended). 0: off (f sees the nearest point alone, as every shipped network was trained).
    The shipped ``small-body`` checkpoint carries 0.015 (README, "The network")."""
    input_matte: bool = True
    """The network sees the person on a white background: training replaces the render's
    background using its mask, and ``reconstruct`` mattes the photo with the detector's
    segmentation (the paper's supplementary notes that matted images work well). Makes the
    figure/ground part of the problem trivial, which a CPU-sized training budget needs."""

    def __post_init__(self) -> None:
        _check(self.image_size >= 16 and self.image_size % (2 ** (len(self.enc_channels) - 1)) == 0,
               f"image_size {self.image_size} must be >= 16 and divisible by 2^(encoder layers - 1)")
        _check(len(self.dec_channels) <= len(self.enc_channels) - 1,
               "dec_channels may have at most len(enc_channels) - 1 layers")
        _check(self.mlp_depth >= 2, "mlp_depth must be >= 2")
        _check(self.illum_dim > 0 and self.feature_dim > 0, "illum_dim and feature_dim must be > 0")
        _check(self.body_blend >= 0, f"body_blend must be >= 0, got {self.body_blend}")
        _check(self.body_residual > 0 and 0 <= self.body_carve <= self.body_residual,
               f"body_carve {self.body_carve} must lie in [0, body_residual = {self.body_residual}]")
        _check(0 <= self.body_residual_arms <= self.body_residual,
               f"body_residual_arms {self.body_residual_arms} must lie in [0, body_residual = {self.body_residual}]")
        _check(self.body_residual_arms == 0 or self.body_carve <= self.body_residual_arms,
               f"body_carve {self.body_carve} must not exceed body_residual_arms {self.body_residual_arms}")
        _check(self.prior in PRIORS, f"prior {self.prior!r} is not one of {', '.join(PRIORS)}")
        _check(self.feature_interp in FEATURE_INTERPS,
               f"feature_interp {self.feature_interp!r} is not one of {', '.join(FEATURE_INTERPS)}")

    @property
    def carve_bound(self) -> float:
        """How far (m) f may carve into the body: ``body_carve``, or ``body_residual`` when 0."""
        return self.body_carve or self.body_residual

    # presets -------------------------------------------------------------------------------
    @classmethod
    def tiny(cls) -> "ModelConfig":
        """For tests: runs in milliseconds. Its prior is a 0.5 m sphere: the analytic shape the
        tests' toy datasets are made of. Reads its features bilinearly, as every tiny model did
        before ``feature_interp`` existed (tests/model checks the other modes on it)."""
        return cls(name="tiny", image_size=32, enc_channels=(8, 16, 16), dec_channels=(16,),
                   feature_dim=8, mlp_width=32, mlp_depth=3, pe_freqs=2, shading_width=16,
                   shading_depth=2, illum_dim=16, prior_axes=(0.5, 0.5, 0.5),
                   init_sharpness=20.0, input_matte=False, feature_interp="bilinear")

    @classmethod
    def small(cls) -> "ModelConfig":
        """CPU-trainable default: the shipped model."""
        return cls()

    @classmethod
    def small_body(cls) -> "ModelConfig":
        """``small`` with the body prior: the network learns clothing and hair around the Anny
        body fitted to the photo."""
        return cls(name="small-body", prior="body")

    @classmethod
    def paper(cls) -> "ModelConfig":
        """The paper's sizes (§3.4): 13-layer U-Net, 64 -> 512 filters, 256-d features,
        8 x 512 MLP with a skip to the middle, 3 x 256 shading network, 16-d light code."""
        return cls(name="paper", image_size=512,
                   enc_channels=(64, 128, 256, 512, 512, 512, 512),
                   dec_channels=(512, 512, 512, 256, 256, 256),
                   convs_per_layer=2, feature_dim=256, mlp_width=512, mlp_depth=8,
                   pe_freqs=6, shading_width=256, shading_depth=3, illum_dim=16,
                   feature_interp="bilinear", input_matte=False)

    @classmethod
    def preset(cls, name: str) -> "ModelConfig":
        presets = {"tiny": cls.tiny, "small": cls.small, "small-body": cls.small_body, "paper": cls.paper}
        if name not in presets:
            raise ConfigError(f"unknown model preset {name!r}; choose one of {', '.join(presets)}")
        return presets[name]()

    # (de)serialisation ---------------------------------------------------------------------
    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ModelConfig":
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"model config is not valid JSON ({exc.msg})") from None
        if not isinstance(raw, dict):
            raise ConfigError("model config must be a JSON object")
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = set(raw) - set(names)
        if unknown:
            raise ConfigError(f"model config has unknown fields {sorted(unknown)}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}
        if "feature_interp" not in kwargs:
            # Written before the field existed (all such weights were trained with bilinear
            # reads): read it as its preset reads today, so the shipped `small` weights get the
            # B-spline's smooth normals and a `paper` model keeps the paper's bilinear b.
            base = kwargs.get("name")
            kwargs["feature_interp"] = (cls.preset(base).feature_interp
                                        if base in ("tiny", "small", "small-body", "paper") else "bilinear")
        try:
            return cls(**kwargs)
        except TypeError as exc:
            raise ConfigError(f"model config is malformed ({exc})") from None


@dataclass(frozen=True)
class MeshConfig:
    """Octree mesh extraction (paper §4, suppl. "Inference timings")."""

    resolution: int = 256
    """Final grid resolution along the longest side of the surface's bounding box (power of two)."""
    coarse_resolution: int = 32
    """Resolution of the first probe over the whole reconstruction volume."""
    batch_points: int = 64 ** 3
    """SDF queries per network call."""
    band: float = 1.5
    """The coarse probe keeps a cell when min |sdf| over its corners is below band x its
    diagonal (a Lipschitz margin: learned SDFs are not exact distances); the kept cells' box is
    the surface's bounding box, over which the final grid is laid."""
    refine_band: float = 0.25
    """The same test between the probe and the last level (which refines only cells whose corners
    straddle zero, ``octree.FINAL_BAND``). A narrow band costs no surface that the coarse levels
    see: the last level follows every piece they find through the finest grid until it is
    closed (``octree._follow_surface``), so only pieces detached from all others and missed by
    every level are lost, and pieces under 5 % of the person are dropped as floaters anyway.
    1.5 (the probe's) until 2026-12-18. Measured on the example photo with the shipped network
    (SDF queries at 256^3, the mesh identical bit for bit each time): bands 1.5 / 1.0 / 0.5 /
    0.25 with the last level's old band 0.25: 354,339 / 316,569 / 277,755 / 259,661; 0.25 with
    the last level's 0: 201,940; the same meshes on 8 more photos and generated pictures."""
    bbox_margin: float = 0.03
    """Margin (m) added around the surface's bounding box found by the coarse probe."""
    silhouette: bool = False
    """When the person's matte is known (``reconstruct --silhouette`` with detection;
    ``evaluate --silhouette``), keep the surface inside the matte's cone: the SDF evaluated is a
    smooth maximum of sdf and the distance outside the cone (:mod:`phorhum_cli.geometry.silhouette`).
    Off in this config (``evaluate`` compares with earlier sessions without it); ``reconstruct``
    turns it on by default since the twenty-seventh session: with the detector's refined matte and
    ``silhouette_inflate``, on the 25 test examples Ch 2.40 -> 2.35, IoU 0.725 -> 0.729, N / S / A
    PSNR +0.41 / +0.38 / +0.32 dB, NC 0.859 -> 0.858 (README "Mesh extraction")."""
    silhouette_margin: float = 0.002
    """How far (share of the matte's side) the surface may reach past the matte's 0.5 contour."""
    silhouette_blend: float = 0.02
    """Width (m) over which the field's surface and the cone's meet (a smooth maximum; 0: max)."""
    silhouette_inflate: float = 0.006
    """With ``silhouette``: lower the SDF by up to this much (m) where a point projects onto the
    matte's rim, so the surface reaches out to the outline the cone then cuts (0: off). The field
    read from a 128² input lies a few millimetres inside the outline of thin, convex parts. On the
    25 test examples (true matte) 6 mm over 12 mm: front mask IoU 0.904 -> 0.912, N / S / A PSNR
    +0.25 / +0.14 / +0.13 dB, IoU 0.752 -> 0.749 (README "Mesh extraction")."""
    silhouette_inflate_band: float = 0.012
    """Depth (m, lateral distance inside the cone) over which the inflation fades from its full
    value at the outline to 0."""
    precision: str = "auto"
    """Arithmetic of f's layers in the octree and the colour pass of ``reconstruct``: ``fp32``;
    ``bf16``: bfloat16 products summed in float32 (the octree: ``ImplicitField._forward_frozen_bf16``,
    its input split into two bfloat16 parts; the colour pass: torch's autocast), the body,
    feature and Fourier inputs computed in float32; ``auto``: bf16 where the CPU multiplies
    bfloat16 natively (AVX512-BF16 or AMX, ``model.fields.bf16_native``), else fp32. Training stays
    float32; ``evaluate`` meshes the way ``reconstruct`` does. On the example photo (shipped network, 256^3):
    vertices 0.16 mm from the fp32 mesh's (Chamfer-L1), normals 0.16 deg from fp32's on
    average; the octree's MLP 2.2-3x and the colour pass 1.6-2x faster on this machine's 2 cores
    (README "Speed")."""

    def __post_init__(self) -> None:
        r = self.resolution
        _check(r >= 8 and (r & (r - 1)) == 0, f"resolution {r} must be a power of two >= 8")
        c = self.coarse_resolution
        _check(c >= 4 and (c & (c - 1)) == 0 and c <= r,
               f"coarse_resolution {c} must be a power of two between 4 and resolution")
        _check(self.batch_points > 0, "batch_points must be > 0")
        _check(self.band > 0, "band must be > 0")
        _check(self.refine_band >= 0, "refine_band must be >= 0")
        _check(0.0 <= self.silhouette_margin < 0.5, f"silhouette_margin {self.silhouette_margin} must be in [0, 0.5)")
        _check(self.silhouette_blend >= 0.0, f"silhouette_blend {self.silhouette_blend} must be >= 0")
        _check(0.0 <= self.silhouette_inflate <= 0.05, f"silhouette_inflate {self.silhouette_inflate} must be in [0, 0.05] m")
        _check(self.silhouette_inflate_band > 0.0, f"silhouette_inflate_band {self.silhouette_inflate_band} must be > 0")
        _check(self.precision in ("auto", "fp32", "bf16"), f"precision {self.precision!r} must be auto, fp32 or bf16")
