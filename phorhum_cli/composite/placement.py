"""Where the people of a group photo stand, in one camera frame shared by all of them.

Each person of a group photo is reconstructed from its own square crop, in phorhum's crop
camera (``phorhum_cli.camera``: focal FOCAL in crop NDC, looking at the person) and with its
depth normalised to SUBJECT_DISTANCE. The fitted Anny body (``body.json``) says how far away the
person really is (its translation, in metres, for a body of its fitted height). This module maps
every person back into the photo's own camera:

* the photo's camera has its principal point at the image centre and a vertical field of view
  that a single photo cannot tell (``fov_y_deg``: phorhum's 43.6 degrees unless given);
* the crop is a virtual camera at the same centre, rotated to look along the ray through the
  person's root (yaw, then pitch, no roll: a perspective crop), whose focal is
  FOCAL * crop_side / 2 photo pixels;
* the person keeps its metric size and moves along the ray through its root to the depth
  (camera z) where the photo's focal gives it the height it has in the photo; far from the
  image centre the photo draws it up to 1 / cos(angle) wider than the crop did (perspective);
* optionally (``ground_align``), everyone whose feet are in the picture is scaled about the camera
  centre so that all feet lie on one level ground plane (the median feet height): scaling about
  the camera centre leaves the picture unchanged, and a shared ground is better evidence of
  relative depth than each fitted body's height alone.

Frames follow ``phorhum_cli.camera`` (x right, y down, z forward, metres). Only numpy here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import camera


@dataclass(frozen=True)
class PhotoCamera:
    """The group photo's camera: principal point at the image centre, square pixels."""

    width: int
    height: int
    focal_ndc: float
    """Vertical focal length in NDC (image half-height = 1), as the composite camera uses."""

    @property
    def focal_px(self) -> float:
        return self.focal_ndc * self.height / 2.0

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float | None = None) -> "PhotoCamera":
        fov = camera.FOV_Y_DEG if fov_y_deg is None else float(fov_y_deg)
        if not 5.0 <= fov <= 150.0:
            from ..errors import ConfigError

            raise ConfigError(f"field of view {fov} degrees is not plausible; give 5 to 150")
        return cls(int(width), int(height), 1.0 / math.tan(math.radians(fov) / 2.0))

    def record(self) -> dict:
        return {"width": self.width, "height": self.height, "focal_ndc": round(self.focal_ndc, 6),
                "fov_y_deg": round(math.degrees(2 * math.atan(1 / self.focal_ndc)), 3),
                "principal_point": "image centre",
                "note": "x right, y down, z forward, metres; a single photo does not give its focal: "
                        "this field of view is assumed"}


def yaw_pitch(R: np.ndarray) -> tuple[float, float]:
    """Degrees (yaw about the vertical, pitch about x) of a rotation made by :func:`crop_rotation`."""
    d = R[:, 2]
    return math.degrees(math.atan2(d[0], d[2])), math.degrees(-math.asin(float(np.clip(d[1], -1, 1))))


def crop_rotation(direction: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the camera axis (0, 0, 1) onto ``direction`` by yaw, then pitch, no roll."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    a = math.atan2(d[0], d[2])
    b = -math.asin(float(np.clip(d[1], -1.0, 1.0)))
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    yaw = np.array([[ca, 0.0, sa], [0.0, 1.0, 0.0], [-sa, 0.0, ca]])  # light.code.rotate_about_vertical
    pitch = np.array([[1.0, 0.0, 0.0], [0.0, cb, -sb], [0.0, sb, cb]])
    return yaw @ pitch


def crop_virtual_camera(transform: dict, cam: PhotoCamera, root: np.ndarray) -> tuple[np.ndarray, float]:
    """The crop seen from the photo camera: (rotation (3, 3) crop camera -> photo camera, focal).

    ``transform``: the crop record of ``phorhum detect`` (crop pixel = scale * photo pixel + offset,
    pixel centres at integers, crop side ``size``); ``root`` (3,): the person's root in the crop
    camera. The rotation turns the ray through the root in the crop onto the ray through the
    same pixel of the photo (yaw then pitch, no roll each), so the root lands on its own pixel
    and the person around it is seen as a camera looking at it would see it. The focal is the
    crop camera's in photo pixels, FOCAL * crop_side / 2.
    """
    s = float(transform["scale"])
    ox, oy = (float(v) for v in transform["offset"])
    size = float(transform["size"])
    uv = camera.FOCAL * np.asarray(root[:2], np.float64) / float(root[2])
    crop_px = (uv + 1.0) * size / 2.0 - 0.5
    photo_px = (crop_px - np.array([ox, oy])) / s
    c0 = np.array([(cam.width - 1) / 2.0, (cam.height - 1) / 2.0])
    d = np.append((photo_px - c0) / cam.focal_px, 1.0)
    return crop_rotation(d) @ crop_rotation(root).T, camera.FOCAL * size / (2.0 * s)


def feet_point(vertices: np.ndarray) -> np.ndarray:
    """(3,) the feet centre of camera-frame vertices (V, 3): box centre in x and z, lowest y."""
    v = np.asarray(vertices, np.float64)
    lo, hi = v.min(0), v.max(0)
    return np.array([(lo[0] + hi[0]) / 2, hi[1], (lo[2] + hi[2]) / 2])


def person_placement(transform: dict, cam: PhotoCamera, vertices: np.ndarray,
                     body_translation: np.ndarray | None) -> dict:
    """One person's placement in the photo's camera frame (a JSON-ready dict).

    vertices (V, 3): the reconstruction (``surface.npz``, crop camera, depth-normalised to
    SUBJECT_DISTANCE); body_translation (3,): the fitted body's translation in metres in the same
    crop camera (``body.json``), or None (no body fit: the nominal distance is assumed).
    Keys: ``rotation`` (crop camera -> photo camera), ``metric_scale`` (result frame -> metres),
    ``depth_scale`` (metric crop frame -> photo frame along the root's ray), ``root`` and ``feet``
    (photo frame, m), ``yaw_deg``, ``pitch_deg``, ``height_m``, ``source``. A point x of
    ``surface.npz`` lands at ``rotation @ (metric_scale * x - t + depth_scale * t)`` with t the
    body translation (:func:`to_photo_frame`).
    """
    if body_translation is None:
        t = np.array(camera.BOX_CENTER, np.float64)
        source = "nominal distance (no body fit)"
    else:
        t = np.asarray(body_translation, np.float64).reshape(3)
        source = "fitted body"
    R, f_crop = crop_virtual_camera(transform, cam, t)
    metric = float(t[2]) / camera.SUBJECT_DISTANCE
    # The root goes along its photo ray to the depth (camera z) where the photo's focal draws
    # the person as tall as the crop did: z = t_z * focal / f_crop.
    d = R @ (t / np.linalg.norm(t))
    depth_scale = cam.focal_px / f_crop * float(t[2]) / (np.linalg.norm(t) * d[2])
    rec = {"rotation": R.tolist(), "body_translation": t.tolist(), "metric_scale": metric,
           "depth_scale": depth_scale, "source": source}
    feet = to_photo_frame(rec, feet_point(vertices)[None])[0]
    root = R @ (t * depth_scale)
    v = np.asarray(vertices, np.float64)
    yaw, pitch = yaw_pitch(R)
    rec.update(root=root.tolist(), feet=feet.tolist(), yaw_deg=yaw, pitch_deg=pitch,
               height_m=float((v[:, 1].max() - v[:, 1].min()) * metric), ground_scale=1.0)
    return rec


def to_photo_frame(placement: dict, points: np.ndarray) -> np.ndarray:
    """Map result-frame points (N, 3) of one person into the photo's camera frame: (N, 3)."""
    R = np.asarray(placement["rotation"], np.float64)
    t = np.asarray(placement["body_translation"], np.float64)
    k = float(placement.get("ground_scale", 1.0))
    x = np.asarray(points, np.float64) * placement["metric_scale"] - t + placement["depth_scale"] * t
    return k * (x @ R.T)


def align_to_ground(placements: list[dict], usable: list[bool]) -> float | None:
    """Scale each usable person about the camera so all feet share the median feet height.

    ``usable``: people whose feet are in the picture. Updates ``ground_scale``, ``root``, ``feet``
    and ``height_m`` in place; returns the ground height (m below the camera), or None when no
    one is usable (people above the horizon's feet, or none with feet in view).
    """
    ys = [p["feet"][1] for p, u in zip(placements, usable) if u and p["feet"][1] > 0.05]
    if not ys:
        return None
    ground = float(np.median(ys))
    for p, u in zip(placements, usable):
        if not u or p["feet"][1] <= 0.05:
            continue
        k = ground / p["feet"][1]
        p["ground_scale"] = k * p.get("ground_scale", 1.0)
        p["root"] = [k * c for c in p["root"]]
        p["feet"] = [k * c for c in p["feet"]]
        p["height_m"] *= k
    return ground


def composite_placement(p: dict) -> dict:
    """The composite's (x, z, yaw, scale) of a placement: feet on the ground, upright, no pitch.

    ``scale`` maps the composite subject's local frame (result frame less its feet point) to metres.
    """
    return {"x": float(p["feet"][0]), "z": float(p["feet"][2]), "yaw": float(p["yaw_deg"]),
            "scale": float(p["metric_scale"] * p.get("ground_scale", 1.0))}


def read_group(folder) -> tuple[dict, list]:
    """A ``reconstruct --all`` group folder: (group.json record, [result folder Path per person]).

    MeshError when it is not one, or when its people have no placement (written by an older
    phorhum: re-run `phorhum reconstruct GROUP.jpg --all`)."""
    from pathlib import Path

    from ..errors import MeshError
    from ..io.jsonfile import read_json

    folder = Path(folder)
    rec = read_json(folder / "group.json", MeshError, "group file",
                    "pass the OUT/<photo>_group folder of `phorhum reconstruct PHOTO --all`")
    people = rec.get("people") if isinstance(rec, dict) else None
    if not isinstance(people, list) or not people:
        raise MeshError(f"{folder}/group.json lists no people; nothing to composite")
    dirs = []
    for p in people:
        if not isinstance(p, dict) or not p.get("result") or not isinstance(p.get("composite"), dict):
            raise MeshError(f"{folder}/group.json has a person without a result or placement; re-run "
                            "`phorhum reconstruct PHOTO --all` with this phorhum")
        dirs.append(folder.parent / p["result"])
    return rec, dirs


def group_layout(rec: dict, subjects: list, width: int, height: int, same_photo: bool):
    """The composite layout (``composite.group.GroupLayout``) of a group record's people.

    ``same_photo``: the scene is the group's own photo, so its camera and placements are used as
    they are (everyone lands where they stood); otherwise the group keeps its relative placement
    (offsets across and in depth, yaw, scale) and is framed in the scene like an automatic layout.
    """
    from .group import FEET_V, HEIGHT_NDC, GroupLayout, Placement

    ps = [Placement(**p["composite"]) for p in rec["people"]]
    if same_photo:
        ground = rec.get("ground_m")
        if ground is None:
            ground = float(np.median([p["placement"]["feet"][1] for p in rec["people"]]))
        return GroupLayout(focal_ndc=float(rec["camera"]["focal_ndc"]), ground=float(ground), placements=ps)
    focal = camera.FOCAL
    half_w = [0.5 * s.size[0] * p.scale for s, p in zip(subjects, ps)]
    x0 = min(p.x - w for p, w in zip(ps, half_w))
    x1 = max(p.x + w for p, w in zip(ps, half_w))
    zc = float(np.median([p.z for p in ps]))
    tall = max(s.size[1] * p.scale for s, p in zip(subjects, ps))
    # the group's middle at depth z0: its tallest spans HEIGHT_NDC there and its width fits
    z0 = max(focal * tall / HEIGHT_NDC, focal * ((x1 - x0) / 2) / (0.9 * width / height))
    z0 = max(z0, zc - min(p.z for p in ps) + 1.0)  # the nearest stays a metre in front of the camera
    out = [Placement(x=p.x - (x0 + x1) / 2, z=p.z - zc + z0, yaw=p.yaw, scale=p.scale) for p in ps]
    # the nearest person's feet where an automatic layout puts feet; the others stand behind
    return GroupLayout(focal_ndc=focal, ground=FEET_V * min(p.z for p in out) / focal, placements=out)
