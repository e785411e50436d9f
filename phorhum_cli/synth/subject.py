"""Seeded clothed people: an Anny body (shape + pose) dressed in garment and hair surfaces.

A :class:`Subject` is a list of closed component meshes, each with its own procedural
material; the solid person is the union of the components (a point is inside the person when
it is inside any component). Everything here is in Anny's body frame (Z up, metres, facing
-Y); :mod:`phorhum_cli.synth.scene` places it in front of the camera.
"""
from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass, field

import numpy as np

from . import garments as G
from .pose import PoseParams, pose_matrices, pose_rotvecs, sample_pose
from .textures import Material, hair_material, random_garment_material, skin_material

log = logging.getLogger(__name__)


@dataclass
class Component:
    """One closed surface of a subject. vertices (V, 3) float, faces (F, 3) int,
    matcoords (V, 3) float material coordinates, material its albedo."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    matcoords: np.ndarray
    material: Material
    hidden: np.ndarray | None = None
    """(V,) bool: vertices known by construction to lie inside another component (a shell's
    inner layer, skin under a shell); they skip the costly visibility query."""


@dataclass
class Subject:
    """A dressed person: components plus the parameters that made it (JSON-able ``meta``)."""

    subject_id: str
    components: list[Component]
    meta: dict = field(default_factory=dict)


class Rig:
    """The Anny model plus per-vertex labels used to cut garments (built once per process).

    region : (V,) str array - torso, neck, head, upperarm, forearm, hand, thigh, shin, foot;
    side : (V,) -1 right, 0 centre, +1 left; limb_s : (V,) position along the limb chain
    (0 at the shoulder/hip joint, 1 at elbow/knee, 2 at wrist/ankle; 0 off the limbs);
    rest : (V, 3) rest-pose vertices of the average phenotype (material coordinates).
    """

    def __init__(self) -> None:
        os.environ.setdefault("ANNY_CACHE_DIR", os.path.expanduser("~/.cache/anny"))
        from phorhum_cli.io.native import init_warp

        init_warp()  # anny's Warp skinning (synth poses with it); keep its banner off stdout
        import torch

        from phorhum_cli.body.deps import import_anny

        anny = import_anny()

        import trimesh

        torch.set_num_threads(1)  # deterministic sums, and one core per worker
        self.torch = torch
        self.model = anny.Anny().to(dtype=torch.float32)
        self.bone_labels = list(self.model.bone_labels)
        self.faces = self.model.faces.numpy().astype(np.int64)
        self.phenotype_labels = list(self.model.phenotype_labels)
        out = self._forward(PoseParams(arm_down_l=0.0, arm_down_r=0.0), {k: 0.5 for k in self.phenotype_labels})
        self.rest = out[0]
        bones = out[1]
        w = self.model.vertex_bone_weights.numpy()
        idx = self.model.vertex_bone_indices.numpy()
        dom = [self.bone_labels[i] for i in idx[np.arange(len(idx)), w.argmax(1)]]
        region, side = [], []
        for name in dom:
            base = name.split(".")[0]
            side.append(1 if name.endswith(".L") else -1 if name.endswith(".R") else 0)
            if base.startswith(("upperarm",)):
                region.append("upperarm")
            elif base.startswith("lowerarm"):
                region.append("forearm")
            elif base.startswith(("wrist", "finger", "metacarpal")):
                region.append("hand")
            elif base.startswith("upperleg"):
                region.append("thigh")
            elif base.startswith("lowerleg"):
                region.append("shin")
            elif base.startswith(("foot", "toe")):
                region.append("foot")
            elif base.startswith("neck"):
                region.append("neck")
            elif base.startswith(("head", "eye")):
                region.append("head")
            else:
                region.append("torso")
        self.region = np.array(region)
        self.side = np.array(side)
        # closed parts: the largest is the skin, the small ones are eyes and mouth
        mesh = trimesh.Trimesh(self.rest, self.faces, process=False)
        lab = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(self.faces))
        self.skin_faces = lab == np.argmax(np.bincount(lab))
        # face landmarks (rest pose) for lips, brows and irises: the two eyeballs are the two
        # smallest closed parts, the mouth cavity the remaining one
        counts = np.bincount(lab)
        parts = [c for c in np.argsort(counts) if c != np.argmax(counts)]
        def part_vertices(c: int) -> np.ndarray:
            return self.rest[np.unique(self.faces[lab == c])]
        eyes = sorted((part_vertices(c) for c in parts[:2]), key=lambda q: -q[:, 0].mean())
        self.eye_centres = np.array([e.mean(0) for e in eyes])
        self.eye_radius = float(np.mean([np.linalg.norm(e - e.mean(0), axis=1).max() for e in eyes]))
        mouth = part_vertices(parts[2]) if len(parts) > 2 else None
        self.mouth = (np.array([0.0, mouth[:, 1].min(), mouth[:, 2].mean()]) if mouth is not None
                      else np.array([0.0, self.eye_centres[:, 1].mean(), self.eye_centres[:, 2].mean() - 0.07]))
        # limb chain coordinate
        self.limb_s = np.zeros(len(self.rest))
        pos = {n: bones[i, :3, 3] for i, n in enumerate(self.bone_labels)}
        for sd, tag in ((1, "L"), (-1, "R")):
            for regs, chain in ((("upperarm", "forearm", "hand"), ("upperarm01", "lowerarm01", "wrist")),
                                (("thigh", "shin", "foot"), ("upperleg01", "lowerleg01", "foot"))):
                sel = np.isin(self.region, regs) & (self.side == sd)
                j = [pos[f"{c}.{tag}"] for c in chain]
                self.limb_s[sel] = _chain_coordinate(self.rest[sel], j)
        self.head_pos = pos["head"]
        self.eye_z = float(pos["eye.L"][2])

    def _forward(self, pose: PoseParams, phenotype: dict) -> tuple[np.ndarray, np.ndarray]:
        P = pose_matrices(pose, self.bone_labels)
        with self.torch.no_grad():
            out = self.model(pose_parameters=P, phenotype_kwargs={k: float(v) for k, v in phenotype.items()})
        return out["vertices"][0].double().numpy(), out["bone_poses"][0].double().numpy()

    def body(self, pose: PoseParams, phenotype: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return posed (vertices (V, 3), vertex normals (V, 3), bone poses (B, 4, 4))."""
        v, bones = self._forward(pose, phenotype)
        return v, G.vertex_normals(v, self.faces), bones


def _chain_coordinate(p: np.ndarray, joints: list[np.ndarray]) -> np.ndarray:
    """Return each point's position along a 2-segment joint chain, in segments (0..2)."""
    best_d = np.full(len(p), np.inf)
    s = np.zeros(len(p))
    for k in range(2):
        a, b = joints[k], joints[k + 1]
        ab = b - a
        t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        d = np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
        better = d < best_d
        s[better] = k + t[better]
        best_d[better] = d[better]
    return s


def sample_phenotype(rng: np.random.Generator) -> dict:
    """Draw Anny phenotype values: adults (and ~15 % teens), both genders, broad builds."""
    g = rng.random()
    gender = rng.uniform(0.0, 0.2) if g < 0.45 else rng.uniform(0.8, 1.0) if g < 0.9 else rng.uniform(0.2, 0.8)
    age = rng.uniform(0.34, 0.45) if rng.random() < 0.15 else rng.uniform(0.45, 0.95)
    return {"gender": float(gender), "age": float(age), "muscle": float(rng.uniform(0.15, 0.85)),
            "weight": float(np.clip(rng.normal(0.45, 0.18), 0.05, 0.95)), "height": float(rng.uniform(0.15, 0.8)),
            "proportions": float(rng.uniform(0.2, 0.8))}


def sample_outfit(rng: np.random.Generator, gender: float = 0.5) -> dict:
    """Draw an outfit description (garment kinds, lengths, looseness, hair); ``gender`` (Anny's,
    0 female .. 1 male) biases skirts, dresses and long hair to the frequencies seen in photos."""
    u = rng.uniform
    male = gender > 0.6
    pb = [0.62, 0.3, 0.04, 0.04] if male else [0.42, 0.13, 0.2, 0.25]
    bottom = str(rng.choice(["trousers", "shorts", "skirt", "dress"], p=pb))
    sleeve = str(rng.choice(["none", "short", "elbow", "long"], p=[0.15, 0.35, 0.1, 0.4]))
    sleeve_s = {"none": -1.0, "short": u(0.2, 0.55), "elbow": u(0.85, 1.15), "long": u(1.75, 1.95)}[sleeve]
    ph = [0.1, 0.2, 0.5, 0.15, 0.05] if male else [0.01, 0.03, 0.26, 0.3, 0.4]
    hair = str(rng.choice(["bald", "buzz", "short", "medium", "long"], p=ph))
    return {
        "top": {"sleeve": sleeve, "sleeve_s": float(sleeve_s), "hem_z": float(u(-0.16, 0.06)),
                "thickness": float(u(0.003, 0.008)), "loose": float(u(0.0, 0.05) if rng.random() < 0.6 else u(0.05, 0.09)),
                "jacket": bool(rng.random() < 0.2 and sleeve == "long")},
        "bottom": {"kind": bottom, "waist_z": float(u(0.06, 0.14)),
                   "leg_s": float({"trousers": u(1.85, 1.97), "shorts": u(0.3, 0.9), "skirt": u(0.5, 1.6), "dress": u(0.6, 1.9)}[bottom]),
                   "thickness": float(u(0.004, 0.009)), "loose": float(u(0.0, 0.06)), "flare": float(u(0.0, 0.06))},
        "shoes": {"kind": str(rng.choice(["none", "shoes", "boots"], p=[0.08, 0.77, 0.15])), "thickness": float(u(0.006, 0.014))},
        "hair": {"kind": hair, "volume": float(u(0.008, 0.035)), "length": float(u(0.05, 0.4)),
                 "hairline": float(u(0.022, 0.035) if rng.random() < 0.3 else u(0.04, 0.06))},
    }


def generate_subject(rng: np.random.Generator, rig: Rig, subject_id: str) -> Subject:
    """Return a dressed subject drawn from ``rng`` (deterministic for a given rng state)."""
    for _ in range(8):  # keep adults/teens in a plausible metric height range
        phen = sample_phenotype(rng)
        pose = sample_pose(rng)
        v, n, bones = rig.body(pose, phen)
        height = float(v[:, 2].max() - v[:, 2].min())
        if 1.45 <= height <= 2.02:
            break
    outfit = sample_outfit(rng, phen["gender"])
    skin, tone = skin_material(rng)
    hmat = hair_material(rng)
    skin = dataclasses.replace(skin, params={
        "lips": [float(rig.mouth[0]), float(rig.mouth[1]), float(rig.mouth[2]), 0.024, 0.0095],
        "brows": [[float(x) for x in c] for c in rig.eye_centres], "eye_radius": rig.eye_radius,
        "brow_color": [float(x) for x in np.asarray(hmat.colors[0]) * 0.8],
        "lip_color": [float(x) for x in np.asarray(skin.colors[0]) * np.array(rng.uniform([0.75, 0.5, 0.5], [0.9, 0.65, 0.65]))]})
    iris = tuple(float(x) for x in [(0.25, 0.15, 0.08), (0.12, 0.07, 0.04), (0.25, 0.35, 0.5), (0.3, 0.35, 0.2)][int(rng.integers(4))])
    eye_mat = Material("eye", ((0.85, 0.82, 0.78), iris, (0.02, 0.02, 0.02)), grain=0.0,
                       params={"centres": rig.eye_centres.tolist(), "radius": rig.eye_radius})
    F, rest, reg, s = rig.faces, rig.rest, rig.region, rig.limb_s
    comps = [Component("skin", v, F[rig.skin_faces], rest, skin),
             Component("eyes", v, F[~rig.skin_faces], rest, eye_mat)]
    names: list[str] = []
    covered = np.zeros(len(v), dtype=bool)  # skin vertices under a shell

    def shell(name: str, mask: np.ndarray, offset: np.ndarray, iters: int, mat: Material) -> None:
        res = G.offset_shell(v, n, F[rig.skin_faces], mask, np.maximum(offset, 0.001), iters)
        if res is not None:
            sv, sf, src = res
            hidden = np.zeros(len(sv), dtype=bool)
            hidden[len(sv) // 2:] = True  # the inner layer, under the skin
            covered[src] = True
            comps.append(Component(name, sv, sf, rest[src], mat, hidden))
            names.append(name)

    z = rest[:, 2]
    arm = np.isin(reg, ("upperarm", "forearm"))
    leg = np.isin(reg, ("thigh", "shin"))
    top, bot = outfit["top"], outfit["bottom"]
    top_mat = random_garment_material(rng, "top")
    bot_mat = top_mat if bot["kind"] == "dress" else random_garment_material(rng, "bottom")
    # top (and the bodice of a dress)
    chest_z = 0.3
    hem = top["hem_z"] if bot["kind"] != "dress" else bot["waist_z"] - 0.04
    mask_top = ((reg == "torso") & (z > hem)) | (arm & (s < top["sleeve_s"]))
    g = np.where(reg == "torso", np.clip((chest_z - z) / 0.4, 0, 1), np.clip(s / 2.0, 0, 1))
    shell("top", mask_top, top["thickness"] + top["loose"] * g, 2 + int(top["loose"] * 120), top_mat)
    if top["jacket"]:
        jmat = random_garment_material(rng, "top")
        mask_j = ((reg == "torso") & (z > hem - 0.08)) | (arm & (s < 1.9)) | ((reg == "thigh") & (s < 0.15))
        shell("jacket", mask_j, 0.012 + top["thickness"] + top["loose"] * g, 6, jmat)
    # bottom
    waist = bot["waist_z"]
    if bot["kind"] in ("trousers", "shorts"):
        mask_b = ((reg == "torso") & (z < waist)) | (leg & (s < bot["leg_s"]))
        gb = np.where(leg, np.clip(s / 2.0, 0, 1), 0.0)
        shell("trousers" if bot["kind"] == "trousers" else "shorts", mask_b, bot["thickness"] + bot["loose"] * gb, 3, bot_mat)
    else:
        # skirt/dress: short tight shorts-like shell under it keeps the crotch closed, then a tube
        mask_b = ((reg == "torso") & (z < waist)) | (leg & (s < 0.15))
        shell("skirt_top", mask_b, np.full(len(v), bot["thickness"]), 3, bot_mat)
        body_pts = v[np.isin(reg, ("torso", "thigh", "shin", "foot"))]
        bsel = np.isin(reg, ("torso",)) & (np.abs(z - waist) < 0.03)
        z_top = float(v[bsel, 2].mean())
        lsel = leg & (np.abs(s - bot["leg_s"]) < 0.08)
        z_bot = float(v[lsel, 2].mean()) if lsel.any() else z_top - 0.5
        centre = v[bsel].mean(0)
        levels = np.linspace(z_top, z_bot, 14)
        angles = np.linspace(-np.pi, np.pi, 48, endpoint=False)
        r = G.radial_profile(body_pts, centre, levels, angles, 0.5 * abs(z_top - z_bot) / 13 + 0.02)
        r = G.smooth_circular(r + 0.008 + bot["thickness"], 3)
        for i in range(1, len(levels)):  # cloth hangs: never narrower below, plus flare
            r[i] = np.maximum(r[i], r[i - 1]) + bot["flare"] / len(levels)
        centres = np.repeat(centre[None], len(levels), 0)
        centres[:, 2] = levels
        sv, sf = G.loft(centres, r, angles)
        comps.append(Component("skirt", sv, sf, sv - centre, bot_mat))
        names.append("skirt")
    # shoes
    sh = outfit["shoes"]
    if sh["kind"] != "none":
        smat = random_garment_material(rng, "shoes")
        lim = 1.93 if sh["kind"] == "shoes" else 1.6
        mask_s = (reg == "foot") | ((reg == "shin") & (s > lim))
        sole = np.where(n[:, 2] < -0.5, 0.012, 0.0)
        shell("shoes", mask_s, sh["thickness"] + sole, 4, smat)
    # hair
    hr = outfit["hair"]
    if hr["kind"] != "bald":
        hz, hy = rig.eye_z, rig.head_pos[1]
        on_head = reg == "head"
        hairline = hr["hairline"] if hr["kind"] != "buzz" else max(hr["hairline"], 0.05)
        scalp = on_head & ((z > hz + hairline) | ((rest[:, 1] > hy + 0.02) & (z > hz - (0.1 if hr["kind"] != "buzz" else 0.06))))
        vol = 0.003 if hr["kind"] == "buzz" else hr["volume"]
        top_boost = np.clip((z - hz) / 0.15, 0, 1) * (0.0 if hr["kind"] == "buzz" else 0.01)
        shell("hair", scalp, vol + top_boost, 3 if hr["kind"] == "buzz" else 10, hmat)
        if hr["kind"] in ("medium", "long"):
            length = hr["length"] if hr["kind"] == "long" else hr["length"] * 0.3
            head_v = v[on_head]
            hc = head_v.mean(0)
            z0 = float(hc[2])
            z1 = float(v[reg == "neck", 2].min()) - length
            levels = np.linspace(z0, z1, 10)
            pts = v[np.isin(reg, ("head", "neck", "torso")) & (np.abs(v[:, 0] - hc[0]) < 0.09)]
            backs = []
            for lz in levels:
                sl = pts[np.abs(pts[:, 2] - lz) < 0.03]
                backs.append(sl[:, 1].max() if len(sl) else hc[1] + 0.09)
            depth = 0.025 + vol
            centres = np.stack([np.full(10, hc[0]), np.array(backs) + 0.3 * depth, levels], 1)
            width = np.linspace(0.085, 0.1 + 0.5 * vol + 0.03 * (hr["kind"] == "long"), 10)
            angles = np.linspace(-np.pi, np.pi, 32, endpoint=False)
            sv, sf = G.loft(centres, np.repeat(width[:, None], 32, 1), angles, depth_scale=depth / width.mean())
            comps.append(Component("hair_long", sv, sf, sv - hc, hmat))
            names.append("hair_long")
    comps[0].hidden = covered.copy()
    meta = {"subject_id": subject_id, "phenotype": {k: round(x, 5) for k, x in phen.items()},
            "height_m": round(height, 4), "pose": pose.to_dict(), "outfit": outfit, "garments": names,
            "skin_tone": round(tone, 4),
            "materials": {c.name: {"pattern": c.material.pattern, "colors": [list(map(lambda x: round(x, 4), col)) for col in c.material.colors]}
                          for c in comps},
            # exact shape and pose of the body (the example adds its placement): phorhum-body/1
            "body": {"phenotype": {k: float(x) for k, x in phen.items()},
                     "bone_rotvecs": {k: [float(x) for x in rv] for k, rv in pose_rotvecs(pose).items()}}}
    return Subject(subject_id, comps, meta)
