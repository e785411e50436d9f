"""A subject placed in front of THE camera, with everything an example needs: ray-cast
buffers, SH lighting, point samples with inside labels and albedo.

Inside/outside of the union of closed components uses one Warp mesh over all components
concatenated: the generalised winding number of a point is the sum over components, so
``winding > 0.5`` is exactly "inside any component", robust to the overlaps between body and
garments (nested shells give 2, not 0).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from phorhum_cli import camera
from phorhum_cli.geometry.meshquery import MeshQuery
from phorhum_cli.render.raycast import RayCaster

from .framing import distance_for_height, framing_of_points
from .garments import vertex_normals
from .subject import Subject

log = logging.getLogger(__name__)

ANNY_TO_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Anny body frame (Z up, facing -Y) -> camera frame (y down): at yaw 0 the subject faces the
camera and its left hand is on the image's right."""

WINDING_ACCURACY = 1.0
"""Beta of Warp's fast winding number (dipole approximation accuracy)."""

VISIBILITY_NUDGE = 1.5e-3
"""Outward offset (m) of a vertex before its inside-another-component test: the fast winding
number needs a point off the own surface; garments are >= 3 mm thick and the skin
under them is hidden by construction (not queried)."""


def rotation_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the camera's vertical (y) axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rotation_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rotation_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@dataclass
class Placement:
    """Rigid placement of a subject: x_cam = R @ x_anny + t."""

    rotation: np.ndarray
    translation: np.ndarray
    yaw: float
    tilt: tuple[float, float]
    distance: float
    height_fraction: float
    centre: tuple[float, float]

    def to_dict(self) -> dict:
        return {"rotation": np.round(self.rotation, 6).tolist(), "translation": np.round(self.translation, 6).tolist(),
                "yaw": round(self.yaw, 6), "tilt": [round(x, 6) for x in self.tilt], "distance": round(self.distance, 5),
                "height_fraction": round(self.height_fraction, 5), "centre_ndc": [round(x, 5) for x in self.centre]}


def place_subject(points: np.ndarray, rng: np.random.Generator, yaw: float | None = None,
                  distance_jitter: float = 0.25, fraction_jitter: float = 0.04, centre_jitter: float = 0.04) -> Placement:
    """Return a placement of a subject with vertices ``points`` (N, 3) in Anny frame.

    Random yaw (full turn unless given), tilt <= 3 deg; the distance makes the person box
    about SUBJECT_HEIGHT_FRACTION (+- jitter) of the image, clamped to SUBJECT_DISTANCE +- 0.25 m;
    the box centre lands near the image centre; the whole person stays inside box_bounds().
    """
    yaw = float(rng.uniform(0.0, 2.0 * math.pi)) if yaw is None else float(yaw)
    tilt = (float(rng.uniform(-0.05, 0.05)), float(rng.uniform(-0.05, 0.05)))
    R = rotation_x(tilt[0]) @ rotation_z(tilt[1]) @ rotation_y(yaw) @ ANNY_TO_CAMERA
    p = points @ R.T
    height = float(p[:, 1].max() - p[:, 1].min())
    frac = camera.SUBJECT_HEIGHT_FRACTION * (1.0 + rng.uniform(-fraction_jitter, fraction_jitter))
    d = distance_for_height(height, frac)
    dmin, dmax = camera.SUBJECT_DISTANCE - distance_jitter, camera.SUBJECT_DISTANCE + distance_jitter
    d = float(np.clip(d, dmin, dmax))
    target = rng.uniform(-centre_jitter, centre_jitter, 2)
    mid = 0.5 * (p.min(0) + p.max(0))
    t = np.array([-mid[0], -mid[1], 0.0])
    for _ in range(3):  # perspective: the measured framing differs from the thin-object guess
        t[2] = d - mid[2]
        for _ in range(2):  # the projection is not linear in the shift: refine the centre
            f, c = framing_of_points(p + t)
            t[:2] += (target - c) * d / camera.FOCAL
        f, c = framing_of_points(p + t)
        d = float(np.clip(d * f / frac, dmin, dmax))
    t[2] = d - mid[2]
    f, c = framing_of_points(p + t)
    t[:2] += (target - c) * d / camera.FOCAL
    lo, hi = camera.box_bounds()
    q = p + t
    margin = 0.01
    shift = np.maximum(lo + margin - q.min(0), 0) - np.maximum(q.max(0) - (hi - margin), 0)
    t = t + shift
    f, c = framing_of_points(p + t)
    return Placement(R, t, yaw, tilt, d, f, (float(c[0]), float(c[1])))


class PlacedScene:
    """All components of a subject concatenated and placed in the camera frame.

    vertices (V, 3), faces (F, 3), normals (V, 3) unit vertex normals, matcoords (V, 3),
    face_comp (F,) component index; ``materials`` per component.
    """

    def __init__(self, subject: Subject, placement: Placement) -> None:
        verts, faces, norms, mats, fcomp, hidden = [], [], [], [], [], []
        off = 0
        R, t = placement.rotation, placement.translation
        for ci, c in enumerate(subject.components):
            used, inv = np.unique(c.faces, return_inverse=True)
            lf = inv.reshape(-1, 3)
            v = c.vertices[used] @ R.T + t
            n = vertex_normals(v, lf)
            verts.append(v)
            norms.append(np.asarray(n))
            mats.append(c.matcoords[used])
            faces.append(lf + off)
            fcomp.append(np.full(len(lf), ci))
            hidden.append(c.hidden[used] if c.hidden is not None else np.zeros(len(used), dtype=bool))
            off += len(v)
        self.vertices = np.concatenate(verts)
        self.faces = np.concatenate(faces).astype(np.int64)
        self.normals = np.concatenate(norms)
        self.matcoords = np.concatenate(mats)
        self.face_comp = np.concatenate(fcomp)
        self.known_hidden = np.concatenate(hidden)
        self.materials = [c.material for c in subject.components]
        self.names = [c.name for c in subject.components]
        tri = self.vertices[self.faces]
        self.face_normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        self.face_area = 0.5 * np.linalg.norm(self.face_normals, axis=1)
        self.face_normals /= np.maximum(2 * self.face_area, 1e-20)[:, None]
        self._caster: RayCaster | None = None
        self._wmesh = None
        self._vis_faces: np.ndarray | None = None
        self._vmesh = None

    # --- attribute interpolation -------------------------------------------------------
    def albedo(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Return albedo (N, 3) in [0, 1] at points given by face (N,) and bary (N, 3)."""
        coords = np.einsum("nk,nkd->nd", bary, self.matcoords[self.faces[face]])
        out = np.zeros((len(face), 3))
        comp = self.face_comp[face]
        for ci in np.unique(comp):
            sel = comp == ci
            out[sel] = self.materials[ci].evaluate(coords[sel])
        return out

    def normal(self, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
        """Return unit interpolated vertex normals (N, 3) at face/bary points."""
        n = np.einsum("nk,nkd->nd", bary, self.normals[self.faces[face]])
        bad = np.linalg.norm(n, axis=1) < 1e-8
        n[bad] = self.face_normals[face[bad]]
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    def vertex_albedo(self) -> np.ndarray:
        """Return the albedo (V, 3) in [0, 1] of every vertex (its first face's material)."""
        comp_of_vertex = np.zeros(len(self.vertices), dtype=np.int64)
        comp_of_vertex[self.faces.ravel()] = np.repeat(self.face_comp, 3)
        out = np.zeros((len(self.vertices), 3))
        for ci in np.unique(comp_of_vertex):
            sel = comp_of_vertex == ci
            out[sel] = self.materials[ci].evaluate(self.matcoords[sel])
        return out

    # --- geometry queries --------------------------------------------------------------
    @property
    def caster(self) -> RayCaster:
        if self._caster is None:
            self._caster = RayCaster(self.vertices, self.faces)
        return self._caster

    def query(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (inside (N,) bool, closest point (N, 3), closest face (N,)) on the union."""
        if self._wmesh is None:
            self._wmesh = MeshQuery(self.vertices, self.faces, winding=True,
                                    accuracy=WINDING_ACCURACY, max_dist=1.0e3)
        return self._wmesh.query(points)

    def barycentric(self, face: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Return barycentric weights (N, 3) of points on their faces."""
        tri = self.vertices[self.faces[face]]  # (N, 3, 3)
        e0, e1, ep = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], points - tri[:, 0]
        d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
        d20, d21 = (ep * e0).sum(1), (ep * e1).sum(1)
        den = np.where(np.abs(d00 * d11 - d01 * d01) > 1e-30, d00 * d11 - d01 * d01, 1e-30)
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
        b = np.clip(np.stack([1.0 - v - w, v, w], 1), 0.0, 1.0)
        return b / np.maximum(b.sum(1, keepdims=True), 1e-12)

    def sample_visible_surface(self, rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (points (count, 3), face (count,), bary (count, 3)) uniform by area on the
        union surface: component surface points not inside another component."""
        cdf = np.cumsum(self.face_area)
        cdf /= cdf[-1]
        pts, fcs, bys = [], [], []
        got = 0
        for _ in range(20):
            m = max(2 * (count - got), 64)
            f = np.minimum(np.searchsorted(cdf, rng.random(m)), len(cdf) - 1)
            r = rng.random((m, 2))
            flip = r.sum(1) > 1
            r[flip] = 1 - r[flip]
            b = np.stack([1 - r[:, 0] - r[:, 1], r[:, 0], r[:, 1]], 1)
            p = np.einsum("nk,nkd->nd", b, self.vertices[self.faces[f]])
            inside, _, _ = self.query(p + 1.5e-3 * self.face_normals[f])
            keep = ~inside
            pts.append(p[keep]); fcs.append(f[keep]); bys.append(b[keep])
            got += int(keep.sum())
            if got >= count:
                break
        p, f, b = np.concatenate(pts)[:count], np.concatenate(fcs)[:count], np.concatenate(bys)[:count]
        return p, f, b

    def visible_faces(self) -> np.ndarray:
        """Return indices (K,) of the faces with a vertex outside every other component: the
        union surface, untrimmed at the curves where components intersect."""
        if self._vis_faces is None:
            vis = self.visible_vertex_mask()
            self._vis_faces = np.flatnonzero(vis[self.faces].any(1))
        return self._vis_faces

    def closest_visible(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (closest point (N, 3), face (N,) index into ``faces``) on the union surface
        (:meth:`visible_faces`), so a point inside a garment gets the garment, not the skin
        beneath it."""
        faces = self.visible_faces()
        if self._vmesh is None:
            self._vmesh = MeshQuery(self.vertices, self.faces[faces], winding=False, max_dist=1.0e3)
        closest, f = self._vmesh.closest_face(points)
        return closest, faces[np.maximum(f, 0)]

    def visible_vertex_mask(self) -> np.ndarray:
        """Return (V,) bool: vertices not inside another component (nudged VISIBILITY_NUDGE outward);
        vertices hidden by construction (``known_hidden``) are not queried."""
        vis = ~self.known_hidden
        q = np.flatnonzero(vis)
        inside, _, _ = self.query(self.vertices[q] + VISIBILITY_NUDGE * self.normals[q])
        vis[q[inside]] = False
        return vis
