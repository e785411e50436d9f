"""Photo albedo: the seen side's colour taken from the full-resolution photo and de-lit.

PHORHUM's image formation (paper §3, eq. 3) is I ≈ a ∘ s(n, l): the photo is the albedo times
the shading of the estimated normals n under the estimated illumination code l. Dividing the
photo by s(n, l) therefore gives the albedo of every surface point the camera sees, at the
photo's resolution rather than the network's 128² input, and it relights consistently with
any other light (a ∘ s(n, l') = I / s(n, l) ∘ s(n, l')).

Per query point x (camera frame):

* **seen?** the camera ray through x first hits the reconstructed mesh within
  ``depth_tolerance`` of x (Embree, :mod:`phorhum_cli.render.raycast`);
* **the input light, refitted** (``light_refit``): the network's 16-d code gets the light's
  direction only roughly right, so before anything is divided the low-order (9 spherical
  harmonics per channel) directional part of s is refitted to the photo itself over the
  confidently seen surface, with the network's albedo as the reference (robust least squares of
  I ≈ a_net · E(n)); s is multiplied by the ratio of the refitted to the network's own SH
  shading, its mean over the seen side kept (so the light's colour and strength stay the
  network's), the ratio clamped to [1 / ``light_refit_limit``, ``light_refit_limit``];
* **de-lit colour** ``I(π(x)) / max(s, floor)``, clamped to 1 keeping its hue: I sampled bilinearly from the photo
  kept in the crop's frame (:func:`crop_photo`; the crop transform of the detector, at the
  photo's own resolution), s interpolated from the mesh's per-vertex s(n, l) of the input light.
  Albedo cannot exceed 1: when more than 1 % of the seen regions would de-light above it, the
  estimated light is too dim and s is scaled up once for the whole surface (``ceiling_percentile``;
  without it a brightly lit face comes out white);
* **weight** w in [0, 1]: the view angle (``cos_lo`` → ``cos_hi``), the distance to the
  reconstructed silhouette and the eroded matte (no background colour bleeds in). Where the photo
  is clipped, I / s is only a lower bound of the albedo: there the larger of it and the matched
  network albedo is taken;
* **network albedo, colour-matched**: the network's albedo times a per-region gain, the
  neighbourhood mean (in log space, over the ``match_neighbours`` nearest confidently seen
  vertices) of de-lit / network. A region is thus the nearby seen surface: the back of a dark
  suit takes the correction measured on its front, so it stays dark all round; where the photo
  sees nothing, the hue is that region's de-lit hue too (``unseen_hue``: the network's own
  luminance kept), so the network's colour blotches do not show behind;
* **result** ``w · de-lit + (1 − w) · matched network``: the blend hides the seam at the
  silhouette, and the unseen side is the matched network albedo;
* **a greyscale photo** (``greyscale_chroma``) holds no colour to de-light, and the network's
  light and albedo are never quite neutral: dividing a grey photo by a bluish estimated light
  made a grey hoodie cream-coloured. Such a photo gets neutral shading and the network
  albedo's luminance, so the person comes out in greys, as the photo shows them.

:class:`PhotoAlbedo` is the one place this is computed: reconstruct's vertex colours, bake's
per-texel atlas (it is an :data:`~phorhum_cli.texture.bake.AlbedoFn`), and through
``surface.npz`` relight and composite.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import camera
from ..errors import ConfigError, MeshError
from ..render.sh import LUMA as REC709_LUMA

log = logging.getLogger(__name__)

ALBEDO_SOURCES = ("photo", "network")
"""Values of ``--albedo``: the de-lit photo on the seen side (default) or the network's field alone."""
LUMA = np.array(REC709_LUMA, np.float32)
"""Rec. 709 luminance weights of a linear RGB colour."""
PHOTO_FILE = "photo.png"
"""The photo in the crop's frame at its own resolution, written into every result folder."""
MATTE_FILE = "photo_matte.png"
"""The detector's person matte in the same frame (absent without a segmentation)."""
BODY_CANONICAL_KEY = "body_canonical"
"""``surface.npz``'s per-vertex rest-pose coordinates of the fitted body (``PhotoAlbedo(body_canonical=...)``),
absent without a body: ``bake`` rebuilds the same colour gains from it."""


@dataclass(frozen=True)
class PhotoAlbedoConfig:
    """Knobs of the photo albedo (defaults measured on the generated test split, eval/albedo/)."""

    max_side: int = 2048
    """Longest side, pixels, of the photo kept in the crop frame (a bigger window is downsampled)."""
    depth_tolerance: float = 0.02
    """Metres: a point is seen when the camera ray's first hit lies within this of it (bake's
    texel points lie on a decimated copy of the mesh)."""
    shading_floor: float = 0.08
    """Shading below this is raised to it before dividing: deep shadow holds no albedo (0.05:
    the same scores on the 20 test examples, 2026-12-21)."""
    cos_lo: float = 0.25
    """View-angle cosine (n · towards camera) at and below which the photo gets no weight."""
    cos_hi: float = 0.6
    """View-angle cosine from which the photo gets full weight."""
    edge_band: float = 0.012
    """Share of the crop side over which the weight rises from the reconstructed silhouette inward."""
    matte_erode: float = 0.006
    """Share of the crop side the matte is eroded by before it weights the photo."""
    saturation: float = 0.985
    """Photo values above this (any channel) are clipped light: I / s is a lower bound there."""
    match_neighbours: int = 256
    """Seen vertices whose de-lit / network ratio is averaged into a vertex's colour gain."""
    match_min_weight: float = 0.5
    """Only vertices seen with at least this weight measure the colour gain."""
    gain_limit: float = 8.0
    """Colour gains are clamped to [1 / gain_limit, gain_limit]."""
    gain_anchors: int = 6000
    """The gains are averaged at about this many vertices spread over the surface and
    interpolated to the rest from the 4 nearest (0: at every vertex). A 256-neighbour mean is
    smooth: on the README photo's 46k-vertex mesh the vertex albedo moves by 0.39 / 4.2 / 15
    levels of 255 (mean / 99th percentile / max) and the gains take 1.5 s instead of 5.1 s."""
    unseen_hue: float = 1.0
    """Share (0..1) of the matched network albedo's hue that is replaced by the hue of the
    de-lit photo over the same ``match_neighbours`` nearest confidently seen vertices (their
    weighted colour sum over its luminance), keeping the network's luminance, scaled by 1 - w
    (none where the photo itself takes over): the unseen side takes its garment's hue from
    where the photo sees it. On ``examples/pifu_ryota.png`` the grey hoodie's back lost the
    network's cyan and brown blotches, and the greyscale ``skimage_camera.png`` came out grey
    all round instead of blue-brown behind (README "Photo albedo"). Generated test split
    (benchmarks/albedo.py --stride 5, cached reconstructions): front (seen) 17.47 -> 17.44 dB,
    back 9.65 -> 9.64, front union 13.52 -> 13.51 (0.5: 17.47 / 9.66 / 13.52): noise there,
    where most garments are one colour all round and the back's score is the silhouette's."""
    body_match_depth: float = 0.25
    """With the fitted body's rest-pose coordinates of every surface point (``PhotoAlbedo(
    body_canonical=...)``), the colour gain and hue of a vertex are matched over the nearest
    confidently seen vertices *in the body's rest frame*, its front-back axis scaled by this
    factor, instead of in 3D: the unseen back of a garment takes the correction measured on its
    front at the same height and side of the same body part, not the nearest seen surface (the
    grazing sides, an arm). On ``examples/pifu_ryota.png`` the grey hoodie's back came out
    two-tone along a diagonal (the 3D nearest seen vertices of its two halves were the two
    sides, de-lit differently) and evens out with it; the generated test split
    (benchmarks/albedo.py --stride 5, 20 examples, cached reconstructions, bodies fitted to the
    pictures) does not move: front (seen) 17.45 -> 17.47 dB, back 9.70 -> 9.66 (union of masks)
    and 14.43 -> 14.42 (where both are seen); 0: the front-back axis ignored (the same scores).
    Vertices farther than the body field's reach from the body keep the 3D match."""
    match_same_garment: float = 0.5
    """The colour gain and seen hue of a vertex fade with how different the network's own albedo
    is there from that of the seen vertices it is matched to: by exp(-(d / this)^2), d the
    difference of their log luminances less ``match_garment_tolerance``. The network tells
    garments apart even where its colours are off, and a pale leg it guessed below a dark jacket
    is not that jacket: Grace Hopper's legs, below the frame of her portrait, came out lavender
    (the navy jacket's hue at the network's pale luminance) and now keep the network's pale grey.
    Generated test split (benchmarks/albedo.py --stride 5, 20 examples, cached reconstructions,
    eval/albedo-same-garment/): front (seen) 17.47 -> 17.51 dB (better in 13, worse in 4), back
    where both meshes are seen 14.42 -> 14.45 (11 / 6), back over the union of masks 9.66 ->
    9.64 (9 / 8); without the tolerance (this 0.7) 17.56 / 14.51, but the network's blotches
    within a garment then keep some of their hue. 0: off."""
    match_garment_tolerance: float = 0.4
    """Log-luminance difference (x1.5) that ``match_same_garment`` ignores: the network's own
    blotches within one garment (the test sphere's +-30 %) keep the full match."""
    body_match: bool = True
    """Match the colour gains in the body's rest frame when it is given (``body_match_depth``)."""
    back_of_head: float = 1.0
    """Share (0..1) of the unseen back of the head whose colour is the de-lit photo's over the
    top of the head as the photo sees it (``head_source_band``: hair, or the scalp of a bald
    head) instead of the colour-matched network albedo, scaled by 1 - w. The back of a head
    resembles its top more than its face, but its nearest seen vertices are the face's edges
    (cheeks, ears, jaw): a black-haired head came out skin-coloured behind
    (``examples/pifu_ryota.png``). The head is found geometrically: the mesh's top ``head_band``
    of its height within ``head_radius`` of its crown's axis (a hand raised above the head is not
    told apart); its back is what lies behind its middle along the fitted body's facing
    (``PhotoAlbedo(forward=...)``; without one the rule is off). Generated test split (20
    examples, cached reconstructions): back 9.64 -> 9.70 dB (better in 11, worse in 4), front
    17.44 -> 17.45. 0: off."""
    head_band: float = 0.13
    """Share of the mesh's height, from its top, that the head occupies (a head is ~1/7.5 of a
    standing person); the rule fades out over its lowest third (chin and neck)."""
    head_radius: float = 0.07
    """Horizontal radius of the head about its crown's vertical axis, as a share of the height."""
    head_source_band: float = 0.04
    """The seen part of the head that gives the colour: its top this share of the height, above
    the forehead (a standing person's hairline lies ~0.03-0.04 below the crown, the eyes ~0.065),
    each seen vertex weighted the more the higher it lies."""
    ceiling_percentile: float = 99.0
    """Albedo cannot exceed 1, so I / s above 1 over a region means the estimated shading is too
    dark: it is scaled up until this percentile of the regional (``match_neighbours`` seen
    vertices) de-lit luminance is 1 (never scaled down; 100 or more: off)."""

    greyscale_chroma: float = 3.0 / 255.0
    """A photo whose person (matte above 0.5; the whole crop without a matte) has 99 % of its
    pixels within this of grey (largest minus smallest channel) is greyscale: its albedo is made
    from the luminance of the shading and of the network's albedo (module docstring; 0: off). A
    JPEG of a grey photo stays within 1-2 levels; a colour photo of a person in grey clothes
    does not (``examples/pifu_ryota.png``, grey hoodie and black trousers: 89 levels at the 99th
    percentile of its matte, its face 37 at the median)."""

    light_refit: bool = True
    """Refit the directional part of the input light's shading to the photo (module docstring).
    Measured on the generated test split (benchmarks/albedo.py --stride 5, 20 examples, shipped
    weights): front PSNR 16.60 -> 17.10 dB, SSIM 0.732 -> 0.744, better in 13 of 20; back 9.58 ->
    9.59. Those renders are lit exactly as 9 SH coefficients model it; a photo's light is not,
    so the fit is robust (Cauchy-weighted) and the correction bounded."""
    light_refit_limit: float = 2.0
    """The refit may scale the shading by at most this factor up or down at any vertex (3.0:
    the same scores on the 20 test examples, 2026-12-21)."""
    light_refit_min_vertices: int = 200
    """Fewer confidently seen vertices than this: no refit (too little of the light is seen)."""
    light_refit_rounds: int = 3
    """Reweighting rounds of the robust fit after the plain least squares."""
    light_refit_prior: float = 0.0
    """Ridge weight pulling the refitted coefficients toward the network's own (per unit of the
    fit's total weight; 0: none)."""
    light_refit_order: int = 9
    """SH coefficients refitted: 9 (bands 0-2) or 4 (bands 0-1: the light's mean and main
    direction; band 2 stays the network's). 4: front 17.30 dB against 9's 17.44 on the 20 test
    examples (2026-12-21)."""

    network_colour_trust: float = 0.0
    """Share (0..1, in log space) of the per-channel gap between the de-lit photo and the network's
    albedo, averaged over the confidently seen surface, that is put down to the estimated light
    rather than to the network: the input light's shading is scaled per channel by
    exp(-trust x mean log(network / de-lit)) before dividing. 0: the light is trusted as is.
    Measured on the generated test split (20 examples, benchmarks/albedo.py): 0.5 gives front
    +0.08 dB (better on 10 of 20) and back +0.05 dB (15 of 20) over 0; 1.0 front -0.06 dB. Off by
    default: on real photos the network's colour is the less reliable one (a dark suit came out
    grey-green), and trusting it halfway turns a 0.1 suit under a 0.5 network guess into 0.22."""

    flatten_edge: float = 0.1
    """Retinex flattening of the shading error (0: off): over the confidently seen surface, a
    change of the de-lit luminance between neighbouring vertices smaller than this (in log
    units, after ``flatten_smooth`` rounds of neighbour averaging) is put down to the estimated
    shading, not to the albedo, and the shading is corrected by a smooth per-vertex factor that
    removes it; larger changes (a print's edge, a garment's border) are kept. Within a region of
    one albedo the de-lit photo then comes out even at its mean level. Measured on the generated
    test split (benchmarks/albedo.py --stride 5, 20 examples, shipped weights, cached
    reconstructions): front PSNR 17.23 -> 17.49 dB (better in 18 of 20), SSIM 0.752 -> 0.771
    (17 of 20), back 9.60 -> 9.62; edge 0.2: 17.35 dB, SSIM 0.759."""
    flatten_smooth: int = 2
    """Neighbour-averaging rounds of the log luminance before its edges are classified."""
    flatten_limit: float = 2.0
    """The flattening may scale the shading by at most this factor up or down at any vertex."""
    flatten_reach: float = 0.001
    """Weight of the pull of the correction toward 1 (per vertex, against 1 per edge): sets how
    far it reaches into the unseen side (~1 / sqrt of it, in edges) and each region's level
    (0.01 / 0.001 / 0.0001: 17.44 / 17.46 / 17.45 dB at edge 0.1, ``flatten_outside`` 1)."""

    flatten_outside: float = 0.01
    """Weight of the mesh edges off the confidently seen surface (against 1 on it), which only
    carry the correction smoothly outward. At 1 the unseen side's smoothness, over more edges
    than the seen side has, held the correction back (the test sphere's wrong shading half
    removed; at 0.01 nearly all): 17.46 dB at 1, 17.51 at 0.1, 17.49 at 0.01 (SSIM 0.769 /
    0.771 / 0.771) on the 20 test examples."""

    def __post_init__(self) -> None:
        if not 0.0 < self.flatten_outside <= 1.0:
            raise ConfigError(f"flatten_outside {self.flatten_outside} must be in (0, 1]")
        if self.flatten_edge < 0 or self.flatten_smooth < 0 or self.flatten_limit < 1.0 or self.flatten_reach <= 0:
            raise ConfigError("flatten_edge and flatten_smooth must be >= 0, flatten_limit >= 1, flatten_reach > 0")
        if self.match_garment_tolerance < 0:
            raise ConfigError(f"match_garment_tolerance {self.match_garment_tolerance} must be >= 0")
        if self.match_same_garment < 0:
            raise ConfigError(f"match_same_garment {self.match_same_garment} must be >= 0 (0: off)")
        if not 0.0 <= self.body_match_depth <= 10.0:
            raise ConfigError(f"body_match_depth {self.body_match_depth} must be in [0, 10]")
        if not 0.0 <= self.network_colour_trust <= 1.0:
            raise ConfigError(f"network_colour_trust {self.network_colour_trust} must be in [0, 1]")
        if not 64 <= self.max_side <= 8192:
            raise ConfigError(f"photo max_side {self.max_side} must be in [64, 8192] pixels")
        if not 0.0 < self.shading_floor < 1.0:
            raise ConfigError(f"shading_floor {self.shading_floor} must be in (0, 1)")
        if not -1.0 <= self.cos_lo < self.cos_hi <= 1.0:
            raise ConfigError(f"need -1 <= cos_lo ({self.cos_lo}) < cos_hi ({self.cos_hi}) <= 1")
        if not 0.0 <= self.greyscale_chroma < 1.0:
            raise ConfigError(f"greyscale_chroma {self.greyscale_chroma} must be in [0, 1)")
        if self.depth_tolerance <= 0 or self.edge_band < 0 or self.matte_erode < 0:
            raise ConfigError("depth_tolerance must be > 0, edge_band and matte_erode >= 0")
        if not 50.0 <= self.ceiling_percentile:
            raise ConfigError(f"ceiling_percentile {self.ceiling_percentile} must be >= 50 (100 or more: off)")
        if self.light_refit_limit < 1.0 or self.light_refit_min_vertices < 9 or self.light_refit_rounds < 0:
            raise ConfigError("light_refit_limit must be >= 1, light_refit_min_vertices >= 9 and light_refit_rounds >= 0")
        if self.light_refit_order not in (4, 9):
            raise ConfigError(f"light_refit_order {self.light_refit_order} must be 4 or 9")
        if not 0.0 <= self.back_of_head <= 1.0 or not 0.0 < self.head_source_band < self.head_band <= 0.5 \
                or self.head_radius <= 0:
            raise ConfigError("back_of_head must be in [0, 1], 0 < head_source_band < head_band <= 0.5 and "
                              "head_radius > 0")
        if self.gain_anchors < 0:
            raise ConfigError(f"gain_anchors {self.gain_anchors} must be >= 0 (0: every vertex)")
        if self.match_neighbours < 1 or self.gain_limit < 1.0:
            raise ConfigError(f"match_neighbours ({self.match_neighbours}) must be >= 1 and "
                              f"gain_limit ({self.gain_limit}) >= 1")


def check_source(albedo: str) -> str:
    """Return ``albedo`` if it names a source (photo | network), else raise ConfigError."""
    if albedo not in ALBEDO_SOURCES:
        raise ConfigError(f"--albedo {albedo!r} is not a source; use one of {', '.join(ALBEDO_SOURCES)}")
    return albedo


def delight(photo: np.ndarray, shading: np.ndarray, floor: float = PhotoAlbedoConfig.shading_floor) -> np.ndarray:
    """Return the de-lit albedo I / max(s, floor) clamped to [0, 1]: photo, shading (..., 3) ->
    (..., 3) float32.

    The clamp keeps the hue: a colour above 1 is divided by its largest channel (a face lit
    brighter than the estimated light says stays skin-coloured instead of clipping to white).
    ``photo`` in [0, 1] (float) or uint8.
    """
    I = np.asarray(photo, np.float32)
    if np.asarray(photo).dtype == np.uint8:
        I = I / 255.0
    a = np.maximum(I / np.maximum(np.asarray(shading, np.float32), floor), 0.0)
    return (a / np.maximum(a.max(-1, keepdims=True), 1.0)).astype(np.float32)


def _smoothstep(lo: float, hi: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def crop_photo(image: np.ndarray, transform: dict | None, mask: np.ndarray | None = None,
               max_side: int = PhotoAlbedoConfig.max_side) -> tuple[np.ndarray, np.ndarray | None]:
    """The photo resampled to the crop's square frame at its own resolution: -> (photo (P, P, 3)
    uint8, matte (P, P) float32 or None).

    ``transform``: the detector's crop transform (``window`` = (x0, y0, side) in photo pixels);
    None for a pre-cropped input, which is padded (white, centred) to a square like
    :func:`~phorhum_cli.io.images.square_resize`. P = min(side, ``max_side``). ``mask``: the
    detector's matte in the crop (any square size), resampled to P.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ConfigError(f"photo must be (H, W, 3), got {img.shape}")
    if transform is None:
        h, w = img.shape[:2]
        s = max(h, w)
        window = ((w - s) / 2.0, (h - s) / 2.0, float(s))
    else:
        window = tuple(float(v) for v in transform["window"])
    side = window[2]
    P = int(min(max_side, max(16, round(side))))
    from ..detect.crop import warp_window

    photo, _ = warp_window(img, window, P, (255, 255, 255))
    matte = None
    if mask is not None:
        matte = cv2.resize(np.asarray(mask, np.float32), (P, P), interpolation=cv2.INTER_LINEAR)
        # quantised as photo_matte.png stores it, so that a PhotoAlbedo built here and one
        # built from the result folder (``phorhum bake`` later) are the same
        matte = (np.clip(matte, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8).astype(np.float32) / 255.0
    return photo, matte


def is_greyscale(photo: np.ndarray, matte: np.ndarray | None, chroma: float = PhotoAlbedoConfig.greyscale_chroma) -> bool:
    """Whether a photo (P, P, 3) in [0, 1] is grey where its matte (P, P) is above 0.5 (the whole
    photo without one): 99 % of those pixels within ``chroma`` of grey (0: never)."""
    if chroma <= 0:
        return False
    ph = np.asarray(photo, np.float32)
    spread = ph.max(-1) - ph.min(-1)  # (P, P)
    if matte is not None and np.shape(matte) == spread.shape and (np.asarray(matte) > 0.5).sum() >= 100:
        spread = spread[np.asarray(matte) > 0.5]
    return bool(np.percentile(spread, 99.0) <= chroma)


def neutral(colour: np.ndarray) -> np.ndarray:
    """Colours (..., 3) -> their Rec. 709 luminance in all three channels, float32; a grey
    colour stays bit for bit what it was (so a result folder rebuilds the same albedo)."""
    c = np.asarray(colour, np.float32)
    y = np.where(c.max(-1) == c.min(-1), c[..., 0], c @ LUMA)
    return np.repeat(y[..., None], 3, axis=-1).astype(np.float32)


def sample_bilinear(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear lookup of an (H, W, C) or (H, W) image at NDC positions uv (N, 2) (the camera's
    convention: ±1 at the outer pixel edges); outside the image the edge value is repeated.
    -> (N, C) or (N,) float32."""
    H, W = image.shape[:2]
    x = np.clip((uv[:, 0] + 1.0) * 0.5 * W - 0.5, 0.0, W - 1.0)
    y = np.clip((uv[:, 1] + 1.0) * 0.5 * H - 0.5, 0.0, H - 1.0)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    img = np.asarray(image, np.float32)
    if img.ndim == 3:
        fx, fy = fx[:, None], fy[:, None]
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


class PhotoAlbedo:
    """Albedo of a reconstructed surface from its photo: call with points (N, 3) -> (N, 3).

    vertices (V, 3) camera frame, faces (F, 3); per vertex ``normals`` (V, 3) unit, ``shading``
    (V, 3) s(n, l) of the input light and ``network_albedo`` (V, 3) in [0, 1]; ``photo``
    (P, P, 3) uint8 or float in [0, 1] in the crop frame (:func:`crop_photo`), ``matte``
    (P, P) in [0, 1] or None; ``forward`` (3,): the way the person faces in the camera frame
    (the fitted body's, ``BodyParams.forward``), which tells the back of the head from the face
    (``back_of_head``; None: that rule is off); ``body_canonical`` (V, 3): per vertex the
    rest-pose coordinates of the nearest point of the fitted body
    (``BodySDF.rest_coordinates``; NaN rows where the body is out of reach), which the colour
    gains are matched in (``body_match_depth``; None: in 3D).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, shading: np.ndarray,
                 network_albedo: np.ndarray, photo: np.ndarray, matte: np.ndarray | None = None,
                 cfg: PhotoAlbedoConfig = PhotoAlbedoConfig(), forward: np.ndarray | None = None,
                 body_canonical: np.ndarray | None = None) -> None:
        from scipy.spatial import cKDTree

        from ..render.raycast import RayCaster

        self.cfg = cfg
        self.vertices = np.asarray(vertices, np.float64)
        self.faces = np.asarray(faces, np.int64)
        V = len(self.vertices)
        if len(self.faces) == 0 or V == 0:
            raise MeshError("photo albedo needs a mesh with faces")
        for name, a in (("normals", normals), ("shading", shading), ("network_albedo", network_albedo)):
            if np.shape(a) != (V, 3):
                raise ConfigError(f"{name} must be ({V}, 3) like the vertices, got {np.shape(a)}")
        if body_canonical is not None and np.shape(body_canonical) != (V, 3):
            raise ConfigError(f"body_canonical must be ({V}, 3) like the vertices, got {np.shape(body_canonical)}")
        self.body_canonical = None if body_canonical is None else np.asarray(body_canonical, np.float32)
        self.normals = np.asarray(normals, np.float32)
        self.shading = np.asarray(shading, np.float32)
        self.network_albedo = np.clip(np.asarray(network_albedo, np.float32), 0.0, 1.0)
        ph = np.asarray(photo)
        if ph.ndim != 3 or ph.shape[2] != 3 or ph.shape[0] != ph.shape[1]:
            raise ConfigError(f"photo must be a square (P, P, 3) image in the crop frame, got {ph.shape}")
        self.photo = ph.astype(np.float32) / 255.0 if ph.dtype == np.uint8 else ph.astype(np.float32)
        self.greyscale = is_greyscale(self.photo, matte, cfg.greyscale_chroma)
        """A greyscale photo: neutral shading and network albedo (module docstring)."""
        if self.greyscale:
            self.shading = neutral(self.shading)
            self.network_albedo = neutral(self.network_albedo)
            self.photo = neutral(self.photo)  # exactly grey (a JPEG's chroma noise gone)
        self.caster = RayCaster(self.vertices, self.faces)
        self.tree = cKDTree(self.vertices)
        self.weight_map = self._weight_map(matte)
        # colour gains from the vertices themselves: the seen ones measure de-lit / network
        delit, w, clipped = self._seen(self.vertices)
        self.light_refit = self._light_refit(w, clipped) if cfg.light_refit else None
        if self.light_refit is not None:
            self.shading = self.shading * self.light_refit
            delit, w, clipped = self._seen(self.vertices)
        self.light_gain = self._light_gain(delit, w, clipped)
        if (self.light_gain != 1.0).any():
            self.shading = self.shading * self.light_gain
            delit, w, clipped = self._seen(self.vertices)
        self.shading_scale = self._shading_scale(w, clipped)
        if self.shading_scale != 1.0:
            self.shading = self.shading * np.float32(self.shading_scale)
            delit, w, clipped = self._seen(self.vertices)
        self.flatten = self._flatten(delit, w, clipped) if cfg.flatten_edge > 0 else None
        if self.flatten is not None:
            self.shading = self.shading * self.flatten[:, None]
            delit, w, clipped = self._seen(self.vertices)
        self.vertex_weight = w
        self.gain, self.hue, self.match_share = self._gains(delit, np.where(clipped, 0.0, w))
        self.head_share, self.head_colour = self._head(delit, np.where(clipped, 0.0, w), forward)
        self._vertex_albedo = self._blend(delit, w, clipped, self._matched(self.network_albedo, self.gain, self.hue, w,
                                                                           self.head_share, self.head_colour,
                                                                           self.match_share))

    # -- image-space weight: reconstructed silhouette and matte -------------------------------
    def _weight_map(self, matte) -> np.ndarray:
        """(P, P) float32 in [0, 1]: 0 on and outside the reconstructed silhouette and the eroded
        matte, rising to 1 over ``edge_band`` of the side inward."""
        import cv2

        P = self.photo.shape[0]
        R = min(P, 512)
        dirs = camera.ray_directions(R, R).reshape(-1, 3)
        sil = self.caster.first_hits(np.zeros_like(dirs), dirs).hit.reshape(R, R)
        dist = cv2.distanceTransform(np.pad(sil, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] / R
        w = _smoothstep(0.0, self.cfg.edge_band, dist - 0.5 / R) if self.cfg.edge_band > 0 else sil.astype(np.float32)
        w = cv2.resize(w.astype(np.float32), (P, P), interpolation=cv2.INTER_LINEAR)
        if matte is not None:
            m = np.clip(np.asarray(matte, np.float32), 0.0, 1.0)
            if m.shape != (P, P):
                m = cv2.resize(m, (P, P), interpolation=cv2.INTER_LINEAR)
            r = int(round(self.cfg.matte_erode * P))
            if r > 0:
                m = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
            w = w * np.clip(2.0 * m - 1.0, 0.0, 1.0)  # confidence: 0 at matte 0.5, full at 1
        return w.astype(np.float32)

    # -- the seen side --------------------------------------------------------------------
    def _seen(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """De-lit photo colour (N, 3), its weight (N,) (0 where unseen) and whether the photo is
        clipped there (N,) bool, at points (N, 3)."""
        cfg = self.cfg
        p = np.asarray(points, np.float64)
        N = len(p)
        delit = np.zeros((N, 3), np.float32)
        w = np.zeros(N, np.float32)
        clipped = np.zeros(N, bool)
        r = np.linalg.norm(p, axis=1)
        ok = r > 1e-6
        d = np.zeros_like(p)
        d[ok] = p[ok] / r[ok, None]
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            return delit, w, clipped
        h = self.caster.first_hits(np.zeros((len(idx), 3)), d[idx])
        seen = h.hit & (r[idx] - h.t < cfg.depth_tolerance)
        idx, face, bary = idx[seen], h.face[seen], h.bary[seen].astype(np.float32)
        if len(idx) == 0:
            return delit, w, clipped
        fv = self.faces[face]  # (K, 3)
        n = (self.normals[fv] * bary[:, :, None]).sum(1)  # (K, 3)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-8)
        s = (self.shading[fv] * bary[:, :, None]).sum(1)  # (K, 3)
        cos = -np.einsum("kd,kd->k", n, d[idx].astype(np.float32))
        uv = camera.project_np(p[idx])  # (K, 2)
        col = sample_bilinear(self.photo, uv)  # (K, 3)
        wk = _smoothstep(cfg.cos_lo, cfg.cos_hi, cos) * sample_bilinear(self.weight_map, uv)
        delit[idx] = delight(col, s, cfg.shading_floor)
        w[idx] = np.clip(wk, 0.0, 1.0)
        clipped[idx] = col.max(1) >= cfg.saturation
        self._colour = np.zeros((N, 3), np.float32)  # the photo's colour (for the light refit)
        self._colour[idx] = col
        self._ratio = np.zeros(N, np.float32)  # luminance of I / s before the clamp (for the ceiling)
        self._ratio[idx] = (col @ LUMA) / np.maximum(s @ LUMA, cfg.shading_floor)
        return delit, w, clipped

    def _light_refit(self, w: np.ndarray, clipped: np.ndarray) -> np.ndarray | None:
        """(V, 3) float32 factor of the input light's shading (``light_refit``), or None.

        Over the confidently seen, unclipped vertices, two SH9 shadings E(n) / pi are fitted per
        channel: one to the network's s (its projection onto the 9 coefficients) and one to
        I / a_net, weighted by w a_net² (the residual I - a_net E(n)) and reweighted by a Cauchy
        function of the residual. Their ratio at every vertex, normalised so the seen side's
        weighted mean shading stays the network's, is the factor."""
        from ..render import sh as SH

        cfg = self.cfg
        sel = (w >= cfg.match_min_weight) & ~clipped
        if sel.sum() < cfg.light_refit_min_vertices:
            return None
        basis = SH.sh_basis(self.normals.astype(np.float64)) * (SH.SH_AL / np.pi)  # (V, 9): s = basis @ L
        B = basis[sel]
        ws = w[sel].astype(np.float64)
        a = np.clip(self.network_albedo[sel].astype(np.float64), 0.02, 1.0)
        s_net = self.shading[sel].astype(np.float64)
        target = self._colour[sel].astype(np.float64) / a
        wt = ws[:, None] * a ** 2  # (K, 3)

        def solve(y: np.ndarray, wc: np.ndarray, k: int = 9, prior: np.ndarray | None = None) -> np.ndarray:
            Bk = B[:, :k]
            Bw = Bk * wc[:, None]
            lam = cfg.light_refit_prior * wc.sum() if prior is not None else 0.0
            rhs = Bw.T @ y + (lam * prior if prior is not None else 0.0)
            return np.linalg.lstsq(Bk.T @ Bw + (lam + 1e-9) * np.eye(k), rhs, rcond=None)[0]  # (k,)

        L_net = np.stack([solve(s_net[:, c], ws) for c in range(3)], 1)  # (9, 3)
        L_fit = L_net.copy()
        k = cfg.light_refit_order
        for c in range(3):
            wc = wt[:, c]
            for _ in range(cfg.light_refit_rounds + 1):
                rest = B[:, k:] @ L_net[k:, c]  # the bands not refitted stay the network's
                L_fit[:k, c] = solve(target[:, c] - rest, wc, k, L_net[:k, c])
                r = target[:, c] - B @ L_fit[:, c]
                scale = 1.4826 * np.median(np.abs(r)) + 1e-6
                wc = wt[:, c] / (1.0 + (r / (2.0 * scale)) ** 2)
        floor = 0.02
        ratio = np.maximum(basis @ L_fit, floor) / np.maximum(basis @ L_net, floor)  # (V, 3)
        seen_s = ws[:, None] * s_net
        ratio *= seen_s.sum(0) / np.maximum((seen_s * ratio[sel]).sum(0), 1e-9)
        lim = cfg.light_refit_limit
        return np.clip(ratio, 1.0 / lim, lim).astype(np.float32)

    def _flatten(self, delit: np.ndarray, w: np.ndarray, clipped: np.ndarray) -> np.ndarray | None:
        """(V,) float32 factor of the shading (``flatten_edge``), or None (too little seen).

        Unknown: k (V,), the log of the factor. Every mesh edge (u, v) asks k_u - k_v = r_uv:
        between two confidently seen, unclipped vertices r is the change of the (smoothed) log
        de-lit luminance when it is below ``flatten_edge`` (shading error, to be removed) and 0
        when above (an albedo edge, across which the shading is continuous); elsewhere r = 0 (the
        factor varies smoothly into the unseen side). ``flatten_reach`` x k_v² pulls it toward 1.
        Solved as sparse least squares (SuperLU on the normal equations)."""
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        cfg = self.cfg
        V = len(self.vertices)
        conf = (w >= cfg.match_min_weight) & ~clipped
        if conf.sum() < cfg.light_refit_min_vertices:
            return None
        L = np.log(np.maximum(delit @ LUMA, 1e-3)).astype(np.float64)
        f = self.faces
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1)
        key = np.unique(e[:, 0] * V + e[:, 1])  # one key per edge: 10x faster than unique(axis=0)
        e = np.stack([key // V, key % V], 1)  # (E, 2) undirected edges
        both = conf[e[:, 0]] & conf[e[:, 1]]
        if cfg.flatten_smooth:
            # neighbour averaging over the confidently seen vertices only
            ec = e[both]
            A = sp.coo_matrix((np.ones(2 * len(ec)), (np.r_[ec[:, 0], ec[:, 1]], np.r_[ec[:, 1], ec[:, 0]])),
                              shape=(V, V)).tocsr() + sp.identity(V, format="csr")
            deg = np.asarray(A.sum(1)).ravel()
            Ls = np.where(conf, L, 0.0)
            for _ in range(cfg.flatten_smooth):
                Ls = np.where(conf, (A @ Ls) / deg, 0.0)
        else:
            Ls = L
        g = Ls[e[:, 0]] - Ls[e[:, 1]]
        r = np.where(both & (np.abs(g) < cfg.flatten_edge), g, 0.0)
        E = len(e)
        # edges off the confidently seen surface only carry the factor smoothly outward: weak, or
        # the large unseen side's smoothness would flatten the seen side's correction instead
        sw = np.where(both, 1.0, np.sqrt(cfg.flatten_outside))
        D = sp.coo_matrix((np.r_[sw, -sw], (np.r_[np.arange(E), np.arange(E)], np.r_[e[:, 0], e[:, 1]])),
                          shape=(E, V)).tocsc()
        M = (D.T @ D + cfg.flatten_reach * sp.identity(V)).tocsc()
        k = spla.splu(M).solve(D.T @ (sw * r))
        lim = np.log(cfg.flatten_limit)
        return np.exp(np.clip(k, -lim, lim)).astype(np.float32)

    def _light_gain(self, delit: np.ndarray, w: np.ndarray, clipped: np.ndarray) -> np.ndarray:
        """(3,) float32 per-channel scale of the input light's shading (``network_colour_trust``)."""
        cfg = self.cfg
        sel = (w >= cfg.match_min_weight) & ~clipped
        if cfg.network_colour_trust <= 0.0 or sel.sum() < 20:
            return np.ones(3, np.float32)
        eps = 0.02
        wt = w[sel, None]
        rho = (wt * (np.log(self.network_albedo[sel] + eps) - np.log(delit[sel] + eps))).sum(0) / wt.sum()
        lim = np.log(cfg.gain_limit)
        return np.exp(-cfg.network_colour_trust * np.clip(rho, -lim, lim)).astype(np.float32)

    def _shading_scale(self, w: np.ndarray, clipped: np.ndarray) -> float:
        """One scale (>= 1) of the input light's shading: raised until the ``ceiling_percentile``
        of the regional de-lit luminance over the confidently seen, unclipped vertices is 1."""
        cfg = self.cfg
        sel = (w >= cfg.match_min_weight) & ~clipped
        if sel.sum() < 20:
            return 1.0
        r = self._ratio[sel]  # luminance of I / s
        scale = 1.0
        if cfg.ceiling_percentile < 100.0:
            # regional means (the nearest match_neighbours seen vertices): one vertex's ratio is
            # noisy (its normal, a pixel of the neighbouring layer), a region's is not
            from scipy.spatial import cKDTree

            pts = self.vertices[sel]
            k = min(cfg.match_neighbours, len(pts))
            _, nb = cKDTree(pts).query(pts[:: max(1, len(pts) // 4000)], k=k, workers=-1)
            regional = r[nb.reshape(-1, k)].mean(1)
            scale *= max(1.0, float(np.percentile(regional / scale, cfg.ceiling_percentile)))
        return scale

    def _matched(self, net: np.ndarray, gain: np.ndarray, hue: np.ndarray, w: np.ndarray,
                 head_share: np.ndarray | None = None, head_colour: np.ndarray | None = None,
                 share: np.ndarray | None = None) -> np.ndarray:
        """The network albedo (N, 3) colour-matched: times its gain, its hue moved toward the
        seen neighbours' ``hue`` (luminance kept) by ``unseen_hue`` x (1 - w) x ``share`` (N,)
        (``match_same_garment``; the gain has it already), w (N,) the photo's weight there: fully where
        the photo sees nothing, not where it takes over anyway; then, on the back of the head,
        toward ``head_colour`` (N, 3) by ``head_share`` (N,) x (1 - w)."""
        m = net * gain
        unseen = (1.0 - np.clip(w, 0.0, 1.0))[:, None]
        if self.cfg.unseen_hue > 0:
            s = self.cfg.unseen_hue * unseen * (1.0 if share is None else share[:, None])
            m = (1.0 - s) * m + s * (m @ LUMA)[:, None] * hue
        if head_share is not None and head_share.any():
            s = head_share[:, None] * unseen
            m = (1.0 - s) * m + s * head_colour
        return m

    def _head(self, delit: np.ndarray, w: np.ndarray, forward: np.ndarray | None
              ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Where the back-of-head rule applies (``back_of_head``): per vertex its share (V,) in
        [0, 1] (before the 1 - w of the photo's weight) and colour (V, 3), the weighted de-lit
        colour of the nearest confidently seen vertices of the head's top; (None, None) where
        there is no head top to see or no ``forward`` (the person's facing, (3,)) to tell its
        back from the face. Camera frame: y points down."""
        from scipy.spatial import cKDTree

        cfg = self.cfg
        if cfg.back_of_head <= 0 or forward is None:
            return None, None
        fwd = np.array([forward[0], forward[2]], np.float64)  # the facing, horizontally (x, z)
        if np.linalg.norm(fwd) < 0.3:  # lying or bent over: no clear back of the head
            return None, None
        fwd /= np.linalg.norm(fwd)
        v = self.vertices
        top, height = v[:, 1].min(), np.ptp(v[:, 1])
        if height <= 0:
            return None, None
        below = (v[:, 1] - top) / height  # 0 at the crown, 1 at the feet
        crown = below < 0.02
        axis = np.median(v[crown][:, [0, 2]], axis=0)  # the crown's vertical axis (x, z)
        radial = np.linalg.norm(v[:, [0, 2]] - axis, axis=1) / height
        head = (below < cfg.head_band) & (radial < cfg.head_radius)
        source = np.flatnonzero(head & (below < cfg.head_source_band) & (w >= cfg.match_min_weight))
        if len(source) < 20:
            return None, None
        # behind the head's middle in depth at the face's height (its grazing sides, the cheeks,
        # keep their colour), from further forward above the eyes (the temples), fading out over
        # the lowest third of the head (chin, neck)
        behind = -(v[:, [0, 2]] - axis) @ fwd  # metres behind the crown's axis
        mid = float(np.median(behind[head]))
        eyes = 0.5 * cfg.head_band
        lo = mid - height * (0.01 + 0.025 * (1.0 - _smoothstep(eyes - 0.015, eyes + 0.005, below)))
        depth = _smoothstep(0.0, 0.03 * height, behind - lo)
        fade = 1.0 - _smoothstep(cfg.head_band * 2.0 / 3.0, cfg.head_band, below)
        share = np.where(head, cfg.back_of_head * depth * fade, 0.0).astype(np.float32)
        colour = np.zeros((len(v), 3), np.float32)
        tgt = np.flatnonzero(share > 0)
        if len(tgt):
            k = min(64, len(source))
            _, nb = cKDTree(v[source]).query(v[tgt], k=k, workers=-1)
            nb = nb.reshape(len(tgt), k)
            wt = (w * (1.0 - below / cfg.head_source_band))[source][nb]
            colour[tgt] = np.einsum("nk,nkc->nc", wt, delit[source][nb]) / np.maximum(wt.sum(1, keepdims=True), 1e-8)
        return share, np.clip(colour, 0.0, 1.0)

    def _gains(self, delit: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per vertex colour gain (V, 3): the weighted log-mean of de-lit / network over the
        nearest confidently seen vertices (1 where nothing is seen); their hue (V, 3): the
        weighted sum of de-lit colour over that of its luminance (luminance 1; grey where
        nothing is seen); and how much of both applies (V,) in [0, 1] (``match_same_garment``;
        the gain has it already). Nearest in the fitted body's rest frame where
        ``body_canonical`` places the vertex (``body_match_depth``), in 3D elsewhere."""
        from scipy.spatial import cKDTree

        cfg = self.cfg
        conf = np.flatnonzero(w >= cfg.match_min_weight)
        V = len(self.vertices)
        if len(conf) == 0:
            log.warning("photo albedo: no surface is confidently seen; the network albedo is used as is")
            return np.ones((V, 3), np.float32), np.ones((V, 3), np.float32), np.zeros(V, np.float32)
        eps = 0.02
        rho = np.log(delit + eps) - np.log(self.network_albedo + eps)  # (V, 3)
        stride = max(1, V // cfg.gain_anchors) if cfg.gain_anchors else 1
        anchors = np.arange(0, V, stride)
        g = np.empty((len(anchors), 3), np.float32)
        hue = np.empty((len(anchors), 3), np.float32)
        src_luma = np.empty(len(anchors), np.float32)  # their network albedo's mean log luminance
        net_luma = np.log(self.network_albedo @ LUMA + eps)  # (V,)
        in_3d = np.ones(len(anchors), bool)
        can = self.body_canonical
        if can is not None and cfg.body_match:
            placed = np.isfinite(can).all(1)
            src = conf[placed[conf]]
            if len(src) >= min(cfg.match_neighbours, len(conf)) // 2:  # enough of the seen side on the body
                space = np.where(placed[:, None], can, 0.0) * np.array([1.0, cfg.body_match_depth, 1.0], np.float32)
                sel = placed[anchors]  # rest frame: Anny's x across, y front-back, z up
                g[sel], hue[sel], src_luma[sel] = self._neighbour_means(space, src, space[anchors[sel]], rho,
                                                                        delit, w, net_luma)
                in_3d = ~sel
        if in_3d.any():
            g[in_3d], hue[in_3d], src_luma[in_3d] = self._neighbour_means(
                self.vertices, conf, self.vertices[anchors[in_3d]], rho, delit, w, net_luma)
        share = np.ones(len(anchors), np.float32)  # how much the match applies (match_same_garment)
        if cfg.match_same_garment > 0:
            d = np.maximum(np.abs(net_luma[anchors] - src_luma) - cfg.match_garment_tolerance, 0.0)
            share = np.exp(-(d / cfg.match_same_garment) ** 2).astype(np.float32)
        g *= share[:, None]  # log gain: 0 (no correction) on what the network makes another garment
        if stride > 1:  # log-gains and hues of the 4 nearest anchors, inverse-distance weighted
            dist, nb = cKDTree(self.vertices[anchors]).query(self.vertices, k=min(4, len(anchors)), workers=-1)
            dist, nb = dist.reshape(V, -1), nb.reshape(V, -1)
            iw = 1.0 / np.maximum(dist, 1e-5)
            iw /= iw.sum(1, keepdims=True)
            g = np.einsum("vk,vkc->vc", iw, g[nb]).astype(np.float32)
            hue = np.einsum("vk,vkc->vc", iw, hue[nb]).astype(np.float32)
            share = np.einsum("vk,vk->v", iw, share[nb]).astype(np.float32)
        lim = np.log(cfg.gain_limit)
        return np.exp(np.clip(g, -lim, lim)).astype(np.float32), hue, share

    def _neighbour_means(self, space: np.ndarray, src: np.ndarray, targets: np.ndarray, rho: np.ndarray,
                         delit: np.ndarray, w: np.ndarray, luma: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Over the ``match_neighbours`` vertices of ``src`` (indices) nearest each target (T, D)
        in ``space`` (V, D), weighted by w: the mean log gain (T, 3), the hue (T, 3) and the mean
        of ``luma`` (V,) (T,)."""
        from scipy.spatial import cKDTree

        k = min(self.cfg.match_neighbours, len(src))
        tree, wc, r, col = cKDTree(space[src]), w[src], rho[src], delit[src]
        g = np.empty((len(targets), 3), np.float32)
        hue = np.empty((len(targets), 3), np.float32)
        lm = np.empty(len(targets), np.float32)
        lum = luma[src]
        step = max(1, 2_000_000 // k)  # bounded memory: (step, k) neighbours at a time
        for i in range(0, len(targets), step):
            _, nb = tree.query(targets[i:i + step], k=k, workers=-1)
            nb = nb.reshape(-1, k)  # (n, k)
            wt = wc[nb]  # (n, k)
            g[i:i + step] = np.einsum("vk,vkc->vc", wt, r[nb]) / np.maximum(wt.sum(1, keepdims=True), 1e-8)
            lm[i:i + step] = (wt * lum[nb]).sum(1) / np.maximum(wt.sum(1), 1e-8)
            csum = np.einsum("vk,vkc->vc", wt, col[nb])  # ratio of sums: steady for dark colours too
            hue[i:i + step] = csum / np.maximum(csum @ LUMA, 1e-4)[:, None]
        return g, hue, lm

    @staticmethod
    def _blend(delit: np.ndarray, w: np.ndarray, clipped: np.ndarray, matched: np.ndarray) -> np.ndarray:
        matched = np.clip(matched, 0.0, 1.0)
        delit = np.where(clipped[:, None], np.maximum(delit, matched), delit)  # clipped: a lower bound
        w = w[:, None]
        return np.clip(w * delit + (1.0 - w) * matched, 0.0, 1.0).astype(np.float32)

    # -- queries --------------------------------------------------------------------------
    def vertex_albedo(self) -> np.ndarray:
        """(V, 3) float32 photo albedo at the mesh's own vertices."""
        return self._vertex_albedo

    def query(self, points: np.ndarray, network_albedo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Photo albedo (N, 3) and photo weight (N,) at points (N, 3) on or near the surface.

        ``network_albedo`` (N, 3): the network's albedo at the points (e.g. queried per texel);
        default: interpolated from the 4 nearest vertices.
        """
        p = np.asarray(points, np.float64)
        dist, nb = self.tree.query(p, k=min(4, len(self.vertices)), workers=-1)
        dist, nb = dist.reshape(len(p), -1), nb.reshape(len(p), -1)
        iw = 1.0 / np.maximum(dist, 1e-5)
        iw /= iw.sum(1, keepdims=True)  # (N, k)
        # every per-vertex quantity blended at once: one gather and one batched (1, k) @ (k, C)
        # product in float32 (4x faster than an einsum per quantity in float64; within 2e-7)
        table, cols = self._query_table()
        mix = np.matmul(iw.astype(np.float32)[:, None, :], table[nb])[:, 0]  # (N, C)
        part = {name: mix[:, a:b] if b - a > 1 else mix[:, a] for name, (a, b) in cols.items()}
        gain, hue, share = part["gain"], part["hue"], part["share"]
        head_share, head_colour = part.get("head_share"), part.get("head_colour")
        net = (part["net"] if network_albedo is None
               else np.clip(np.asarray(network_albedo, np.float32), 0.0, 1.0))
        if self.greyscale and network_albedo is not None:
            net = neutral(net)
        delit, w, clipped = self._seen(p)
        return self._blend(delit, w, clipped, self._matched(net, gain, hue, w, head_share, head_colour, share)), w

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return self.query(points)[0]

    def _query_table(self) -> tuple[np.ndarray, dict[str, tuple[int, int]]]:
        """The per-vertex quantities :meth:`query` interpolates, side by side: (V, C) float32
        and each one's column range (built once)."""
        if getattr(self, "_table", None) is None:
            parts = [("gain", self.gain), ("hue", self.hue), ("share", self.match_share)]
            if self.head_share is not None:
                parts += [("head_share", self.head_share), ("head_colour", self.head_colour)]
            parts.append(("net", self.network_albedo))
            cols, arrays, at = {}, [], 0
            for name, a in parts:
                a = np.asarray(a, np.float32).reshape(len(self.vertices), -1)
                cols[name] = (at, at + a.shape[1])
                at += a.shape[1]
                arrays.append(a)
            self._table = (np.ascontiguousarray(np.concatenate(arrays, 1)), cols)
        return self._table


def photo_albedo_of_result(result_dir: str | Path, surf: dict | None = None,
                           cfg: PhotoAlbedoConfig = PhotoAlbedoConfig()) -> PhotoAlbedo:
    """The :class:`PhotoAlbedo` of a reconstruction folder (surface.npz + photo.png
    [+ photo_matte.png]); MeshError naming what is missing (an older result: re-run reconstruct)."""
    from ..io.images import load_image
    from .bake import read_result_dir

    result_dir = Path(result_dir)
    if surf is None:
        _, surf = read_result_dir(result_dir)
    if not (result_dir / PHOTO_FILE).exists():
        raise MeshError(f"{result_dir} has no {PHOTO_FILE} (written by `phorhum reconstruct` since the photo "
                        "albedo); re-run reconstruct, or pass --albedo network")
    need = [k for k in ("normals", "shading") if k not in surf]
    if need:
        raise MeshError(f"{result_dir}/surface.npz lacks {', '.join(need)}; re-run `phorhum reconstruct`")
    net = surf.get("albedo_network", surf.get("albedo"))
    can = surf.get(BODY_CANONICAL_KEY)  # absent in body-free results and older ones: 3D matching
    photo = load_image(result_dir / PHOTO_FILE)
    matte = None
    if (result_dir / MATTE_FILE).exists():
        matte = load_image(result_dir / MATTE_FILE)[..., 0].astype(np.float32) / 255.0
    return PhotoAlbedo(surf["vertices"], surf["faces"], surf["normals"], surf["shading"], net, photo, matte, cfg,
                       forward=result_forward(result_dir), body_canonical=can)


def result_forward(result_dir: str | Path) -> np.ndarray | None:
    """The facing (3,) of the body a reconstruction folder was made around (its body.json), or
    None (a body-free result, or a body.json that cannot be read: the back-of-head rule is off)."""
    from ..body.params import read_body

    path = Path(result_dir) / "body.json"
    if not path.exists():
        return None
    try:
        return read_body(path)[0].forward
    except ConfigError as exc:
        log.warning("%s; the back of the head keeps the colour-matched network albedo", exc)
        return None


def surface_albedo(surf: dict, albedo: str, where: str = "surface.npz") -> np.ndarray:
    """The per-vertex albedo (V, 3) of a loaded surface.npz for source ``albedo`` (photo | network).

    A result written before the photo albedo holds the network's albedo only: ``photo`` then
    raises MeshError (re-run reconstruct).
    """
    check_source(albedo)
    key = f"albedo_{albedo}"
    if key in surf:
        return surf[key]
    if albedo == "network" and "albedo" in surf:
        return surf["albedo"]  # older results: their albedo is the network's
    raise MeshError(f"{where} has no {albedo} albedo; re-run `phorhum reconstruct`"
                    + (" (the photo albedo is newer than this result) or pass --albedo network"
                       if albedo == "photo" else ""))


def attach_photo_albedo(rec, image: np.ndarray, transform: dict | None, mask: np.ndarray | None,
                        source: str = "photo", cfg: PhotoAlbedoConfig = PhotoAlbedoConfig(),
                        forward: np.ndarray | None = None, body_canonical: np.ndarray | None = None) -> dict:
    """Compute the photo albedo of a fresh :class:`~phorhum_cli.pipeline.Reconstruction` and, for
    ``source`` ``photo``, make it the reconstruction's albedo (``rec.albedo``, ``rec.shaded``).

    ``image`` (H, W, 3) uint8 is the full photo, ``transform`` the detector's crop transform
    (None: ``image`` is the pre-cropped input), ``mask`` the detector's matte in the crop,
    ``forward`` the fitted body's facing and ``body_canonical`` its rest-pose coordinates at the
    vertices (:class:`PhotoAlbedo`).
    Returns what the result folder keeps: ``photo`` (P, P, 3) uint8, ``matte`` (P, P) float32 or
    None, ``albedo_network`` and ``albedo_photo`` (V, 3) float32; and ``photo_albedo``, the
    :class:`PhotoAlbedo` itself (the same one :func:`photo_albedo_of_result` rebuilds from those
    files: ``reconstruct --texture`` bakes with it instead of building it twice).
    """
    import time

    check_source(source)
    t = time.perf_counter()
    photo, matte = crop_photo(image, transform, mask, cfg.max_side)
    net = np.asarray(rec.albedo, np.float32)
    pa = PhotoAlbedo(rec.vertices, rec.faces, rec.normals, rec.shading, net, photo, matte, cfg, forward=forward,
                     body_canonical=body_canonical)
    alb = pa.vertex_albedo()
    if source == "photo":
        rec.albedo = alb
        # a grey photo's person, shaded, is grey too (PhotoAlbedo.greyscale); surface.npz keeps
        # the shading of the light as the network estimated it
        shading = neutral(rec.shading) if pa.greyscale else rec.shading
        rec.shaded = np.clip(alb * shading, 0.0, 1.0).astype(np.float32)
    rec.timings["photo_albedo_s"] = time.perf_counter() - t
    if isinstance(getattr(rec, "stats", None), dict):
        rec.stats["photo_greyscale"] = bool(pa.greyscale)
    log.info("photo albedo: %d x %d photo%s, %.0f %% of the vertices seen", photo.shape[1], photo.shape[0],
             " (greyscale)" if pa.greyscale else "", 100.0 * float((pa.vertex_weight > 0).mean()))
    return {"photo": photo, "matte": matte, "albedo_network": net, "albedo_photo": alb, "photo_albedo": pa}
