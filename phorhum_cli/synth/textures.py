"""Procedural albedo: solid-texture materials evaluated at 3D material coordinates.

A material is a pure function of a point's *material coordinates* (metres, the rest-pose body
frame for skin and shells, the garment's own frame for lofted pieces), so albedo can be
evaluated exactly at any ray hit or sample point, at any resolution, without UVs. Values are
display-referred (sRGB-encoded) reflectance in [0, 1], stored as uint8 in the dataset.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SKIN_PALETTE = np.array([
    [250, 228, 212], [238, 200, 175], [224, 176, 145], [200, 146, 110],
    [170, 116, 84], [135, 88, 62], [100, 64, 45], [66, 42, 30],
], dtype=np.float64) / 255.0
"""Skin tones from very light to very dark; a subject's tone is drawn uniformly along it."""

HAIR_COLOURS = np.array([
    [20, 16, 14], [45, 30, 22], [80, 55, 35], [120, 80, 45], [150, 70, 35],
    [190, 150, 90], [220, 190, 130], [150, 148, 145], [200, 200, 198],
], dtype=np.float64) / 255.0
HAIR_WEIGHTS = np.array([0.25, 0.25, 0.15, 0.1, 0.06, 0.08, 0.04, 0.05, 0.02])
"""Rough frequencies of the hair colours above (dark hair is the most common)."""

PATTERNS = ("solid", "stripes", "checks", "plaid", "noise", "dots", "denim", "motif")


def _hash3(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic lattice hash -> float in [0, 1)."""
    h = (ix.astype(np.int64) * 73856093) ^ (iy.astype(np.int64) * 19349663) ^ (iz.astype(np.int64) * 83492791)
    h = (h ^ (seed * 2654435761)) & 0xFFFFFFFF
    h = (h ^ (h >> 13)) * 1274126177 & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF).astype(np.float64) / float(0x1000000)


def value_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Return smooth 3D value noise in [0, 1] at points p (N, 3) (lattice spacing 1)."""
    i = np.floor(p)
    f = p - i
    f = f * f * (3.0 - 2.0 * f)
    ix, iy, iz = i[:, 0], i[:, 1], i[:, 2]
    out = np.zeros(len(p))
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1]) * (f[:, 2] if dz else 1 - f[:, 2])
                out += w * _hash3(ix + dx, iy + dy, iz + dz, seed)
    return out


def fbm(p: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Return fractal value noise in about [0, 1]: p (N, 3)."""
    total, amp, norm = np.zeros(len(p)), 1.0, 0.0
    for o in range(octaves):
        total += amp * value_noise(p * (2.0 ** o), seed + 17 * o)
        norm += amp
        amp *= 0.5
    return total / norm


@dataclass(frozen=True)
class Material:
    """A procedural albedo. ``colors`` (k, 3) in [0, 1]; ``scale`` (m) the pattern period;
    ``axis`` (3,) the stripe direction in material coordinates; ``seed`` the noise seed."""

    pattern: str
    colors: tuple[tuple[float, float, float], ...]
    scale: float = 0.05
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    seed: int = 0
    grain: float = 0.04
    """Amplitude of the fine multiplicative fabric/skin grain."""
    params: dict = field(default_factory=dict)

    def _face(self, p: np.ndarray, out: np.ndarray) -> np.ndarray:
        return _face_overlay(p, out, self.params) if self.params else out

    def evaluate(self, coords: np.ndarray) -> np.ndarray:
        """Return albedo (N, 3) in [0, 1] at material coordinates coords (N, 3) metres."""
        c = np.asarray(self.colors, dtype=np.float64)
        p = np.asarray(coords, dtype=np.float64)
        n = len(p)
        if n == 0:
            return np.zeros((0, 3))
        axis = np.asarray(self.axis) / np.linalg.norm(self.axis)
        s = self.scale
        if self.pattern in ("solid", "skin", "hair", "eye"):
            out = np.repeat(c[:1], n, axis=0)
            if self.pattern == "skin":  # blotchy redness and freckle-scale variation
                t = fbm(p / 0.04, self.seed, octaves=2)[:, None]
                out = out * (1.0 + 0.10 * (t - 0.5)) + np.array([0.03, -0.01, -0.01]) * (t - 0.5)
                out = self._face(p, out)
            elif self.pattern == "eye" and "centres" in self.params:  # sclera, iris, pupil
                cen = np.asarray(self.params["centres"])
                k = np.argmin(np.linalg.norm(p[:, None] - cen[None], axis=2), axis=1)
                front = -(p[:, 1] - cen[k, 1]) / self.params["radius"]  # the eyes look down -Y
                out = np.where((front > 0.72)[:, None], c[1], out)
                out = np.where((front > 0.93)[:, None], c[2], out)
            elif self.pattern == "hair":  # strands along the axis, streaks across it
                q = p / np.array([0.004, 0.004, 0.004])
                q = q - np.outer(q @ axis, axis) * 0.97
                t = value_noise(q, self.seed)[:, None]
                out = out * (0.75 + 0.5 * t)
        elif self.pattern == "stripes":
            w = self.params.get("duty", 0.5)
            t = (p @ axis) / s
            band = (t - np.floor(t)) < w
            out = np.where(band[:, None], c[0], c[1 % len(c)])
        elif self.pattern in ("checks", "plaid"):
            a2 = np.cross(axis, [1.0, 0.0, 0.0])
            if np.linalg.norm(a2) < 1e-3:
                a2 = np.cross(axis, [0.0, 1.0, 0.0])
            a2 /= np.linalg.norm(a2)
            u = np.floor((p @ axis) / s)
            v = np.floor((p @ a2) / s)
            if self.pattern == "checks":
                out = np.where(((u + v) % 2 == 0)[:, None], c[0], c[1 % len(c)])
            else:
                fu = ((p @ axis) / s) % 1.0 < 0.3
                fv = ((p @ a2) / s) % 1.0 < 0.3
                thin = (((p @ axis) / s) % 1.0 > 0.62) & (((p @ axis) / s) % 1.0 < 0.68)
                out = np.repeat(c[:1], n, axis=0)
                out = np.where(fu[:, None] | fv[:, None], 0.5 * (c[0] + c[1 % len(c)]), out)
                out = np.where((fu & fv)[:, None], c[1 % len(c)], out)
                out = np.where(thin[:, None], c[2 % len(c)], out)
        elif self.pattern == "noise":
            t = fbm(p / s, self.seed)
            out = np.where((t > self.params.get("threshold", 0.55))[:, None], c[1 % len(c)], c[0])
            t2 = fbm(p / (s * 0.5), self.seed + 5)
            out = np.where(((t2 > 0.7) & (len(c) > 2))[:, None], c[2 % len(c)], out)
        elif self.pattern in ("dots", "motif"):
            q = p / s
            cell = np.floor(q)
            jit = np.stack([_hash3(cell[:, 0], cell[:, 1], cell[:, 2], self.seed + k) for k in range(3)], 1)
            centre = cell + 0.5 + (jit - 0.5) * (0.0 if self.pattern == "dots" else 0.5)
            d = np.linalg.norm(q - centre, axis=1)
            r = self.params.get("radius", 0.3)
            if self.pattern == "dots":
                out = np.where((d < r)[:, None], c[1 % len(c)], c[0])
            else:  # big flowers/blobs with a centre
                petal = r * (0.75 + 0.25 * np.cos(5.0 * np.arctan2(q[:, 1] - centre[:, 1], q[:, 0] - centre[:, 0])))
                out = np.where((d < petal)[:, None], c[1 % len(c)], c[0])
                out = np.where((d < 0.3 * r)[:, None], c[2 % len(c)], out)
        elif self.pattern == "denim":
            t = value_noise(p / np.array([0.002, 0.002, 0.02]), self.seed)[:, None]
            fade = fbm(p / 0.15, self.seed + 3)[:, None]
            out = c[0] * (0.8 + 0.35 * t) * (0.85 + 0.4 * fade)
        else:
            raise ValueError(f"unknown pattern {self.pattern!r}")
        if self.grain > 0:
            out = out * (1.0 + self.grain * (value_noise(p / 0.003, self.seed + 99)[:, None] - 0.5))
        return np.clip(out, 0.0, 1.0)


def _face_overlay(p: np.ndarray, out: np.ndarray, params: dict) -> np.ndarray:
    """Paint lips and eyebrows (rest-pose face landmarks in ``params``) over skin albedo."""
    if "lips" in params:
        cx, cy, cz, hw, hh = params["lips"]
        e = ((p[:, 0] - cx) / hw) ** 2 + ((p[:, 2] - cz) / hh) ** 2
        lips = (e < 1.0) & (p[:, 1] < cy + 0.012)
        out = np.where(lips[:, None], np.asarray(params["lip_color"]), out)
    if "brows" in params:
        r = params["eye_radius"]
        for cx, cy, cz in params["brows"]:
            dx = p[:, 0] - cx
            zc = cz + 1.45 * r + 0.004 * (1 - (dx / (1.6 * r)) ** 2)
            brow = (np.abs(dx) < 1.6 * r) & (np.abs(p[:, 2] - zc) < 0.22 * r + 0.1 * r * (dx * np.sign(cx) < 0))
            brow &= p[:, 1] < cy + 0.3 * r
            out = np.where(brow[:, None], np.asarray(params["brow_color"]), out)
    return out


def _random_colour(rng: np.random.Generator, dark: bool | None = None) -> tuple[float, float, float]:
    """Draw a garment colour: HSV with a bias to the muted tones clothes have."""
    import colorsys

    h = rng.random()
    s = rng.choice([rng.uniform(0.0, 0.15), rng.uniform(0.15, 0.6), rng.uniform(0.6, 0.95)], p=[0.4, 0.45, 0.15])
    v = rng.uniform(0.08, 0.35) if dark else rng.uniform(0.25, 0.95)
    if dark is None and rng.random() < 0.3:
        v = rng.uniform(0.05, 0.3)
    return tuple(float(x) for x in colorsys.hsv_to_rgb(h, s, v))


def random_garment_material(rng: np.random.Generator, kind: str = "top") -> Material:
    """Draw a garment material; ``kind`` biases the pattern (trousers: denim/solid)."""
    if kind == "bottom":
        pattern = str(rng.choice(["solid", "denim", "checks", "stripes", "plaid"], p=[0.45, 0.35, 0.05, 0.05, 0.1]))
    elif kind == "shoes":
        pattern = "solid"
    else:
        pattern = str(rng.choice(PATTERNS, p=[0.32, 0.16, 0.08, 0.1, 0.1, 0.08, 0.04, 0.12]))
    cols = [_random_colour(rng) for _ in range(3)]
    if pattern == "denim":
        cols[0] = tuple(float(x) for x in np.array([0.15, 0.22, 0.38]) * rng.uniform(0.6, 1.4) + rng.uniform(-0.03, 0.03, 3))
    if pattern in ("stripes", "checks", "dots"):  # contrast between the two colours
        cols[1] = tuple(float(np.clip(1.0 - x * rng.uniform(0.6, 1.0), 0, 1)) for x in cols[0]) if rng.random() < 0.5 else cols[1]
    axis = [(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (1.0, 0.0, 1.0), (0.0, 1.0, 0.0)][int(rng.integers(4))]
    scale = {"stripes": rng.uniform(0.015, 0.12), "checks": rng.uniform(0.02, 0.1), "plaid": rng.uniform(0.04, 0.12),
             "noise": rng.uniform(0.03, 0.15), "dots": rng.uniform(0.03, 0.1), "motif": rng.uniform(0.08, 0.2)}.get(pattern, 0.05)
    params = {"duty": float(rng.uniform(0.2, 0.6)), "threshold": float(rng.uniform(0.45, 0.65)),
              "radius": float(rng.uniform(0.15, 0.4))}
    return Material(pattern, tuple(cols), float(scale), axis, int(rng.integers(1 << 30)),
                    grain=float(rng.uniform(0.02, 0.12)), params=params)


def skin_material(rng: np.random.Generator) -> tuple[Material, float]:
    """Draw a skin albedo along the tone palette; returns (material, tone in [0, 1])."""
    tone = float(rng.random())
    x = tone * (len(SKIN_PALETTE) - 1)
    i = min(int(x), len(SKIN_PALETTE) - 2)
    col = SKIN_PALETTE[i] * (1 - (x - i)) + SKIN_PALETTE[i + 1] * (x - i)
    col = np.clip(col * rng.uniform(0.95, 1.05) + rng.uniform(-0.02, 0.02, 3), 0, 1)
    return Material("skin", (tuple(float(v) for v in col),), seed=int(rng.integers(1 << 30)), grain=0.03), tone


def hair_material(rng: np.random.Generator) -> Material:
    """Draw a hair albedo (natural colours, a few dyed)."""
    if rng.random() < 0.06:
        col = np.array(_random_colour(rng))
    else:
        col = HAIR_COLOURS[int(rng.choice(len(HAIR_COLOURS), p=HAIR_WEIGHTS))] * rng.uniform(0.85, 1.15)
    return Material("hair", (tuple(float(v) for v in np.clip(col, 0, 1)),), axis=(0.0, 0.0, 1.0),
                    seed=int(rng.integers(1 << 30)), grain=0.0)

