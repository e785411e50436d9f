"""A glTF 2.0 binary (GLB) writer for one skinned mesh, its skeleton and its animation clips.

Written with numpy buffers and a JSON header because trimesh (which writes every other mesh of
phorhum) drops skins, joints and animations on export; the format is small enough to write
directly (glTF 2.0 spec, sections 3.7 "Skins" and 3.11 "Animations").

Layout of the scene: node 0 holds the mesh and the skin and has no transform (the spec says a
skinned mesh's own node transform is ignored); node 1, ``armature``, places the skeleton (a
similarity: rotation, translation and the result's uniform depth-normalisation scale) and is
the parent of the root joint; the joints follow in skeleton order, each with a rigid local
transform. Skinned vertex = sum_i w_i * world(joint_i) @ inverseBind_i @ vertex.
"""
from __future__ import annotations

import io
import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
FLOAT, UNSIGNED_SHORT, UNSIGNED_INT = 5126, 5123, 5125


@dataclass
class SkinnedMesh:
    """A mesh in its bind pose with up to four joint influences per vertex."""

    vertices: np.ndarray
    """(V, 3) float: bind-pose positions in the scene frame (Y up, metres)."""
    faces: np.ndarray
    """(F, 3) int."""
    joints: np.ndarray
    """(V, 4) int: joint indices (into the skeleton's joint list)."""
    weights: np.ndarray
    """(V, 4) float: non-negative, each row summing to 1."""
    colors: np.ndarray | None = None
    """(V, 3) float in [0, 1]: vertex colours (COLOR_0), or None."""
    uv: np.ndarray | None = None
    """(V, 2) float, v up (OpenGL convention; flipped to glTF's v down here), or None."""
    texture_png: bytes | None = None
    """PNG bytes of the base colour texture (with ``uv``), or None."""


@dataclass
class Skeleton:
    """Joint hierarchy in its bind pose."""

    names: list[str]
    """(J,) joint names."""
    parents: np.ndarray
    """(J,) int: parent joint index, -1 for the root (which hangs under the armature node)."""
    local: np.ndarray
    """(J, 4, 4) float: rigid bind-pose transform of each joint relative to its parent (the root's
    relative to the armature)."""
    inverse_bind: np.ndarray
    """(J, 4, 4) float: inverse of each joint's bind-pose world matrix."""
    armature_translation: np.ndarray
    """(3,) float."""
    armature_rotation: np.ndarray
    """(4,) float: unit quaternion (x, y, z, w)."""
    armature_scale: float = 1.0
    """Uniform scale of the armature."""


@dataclass
class Clip:
    """One animation: joint rotations and the armature's placement sampled at the same times
    (linear interpolation; glTF slerps the rotations)."""

    name: str
    times: np.ndarray
    """(T,) float seconds, increasing."""
    joint_rotations: np.ndarray
    """(T, J, 4) float: local rotation quaternion (x, y, z, w) of each joint."""
    armature_translation: np.ndarray
    """(T, 3) float."""
    armature_rotation: np.ndarray
    """(T, 4) float quaternions (x, y, z, w)."""
    meta: dict = field(default_factory=dict)
    """Written into the animation's ``extras``."""


def matrix_to_trs(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(4, 4) similarity -> (translation (3,), quaternion (4,) xyzw, uniform scale)."""
    from scipy.spatial.transform import Rotation

    m = np.asarray(m, np.float64)
    s = float(np.cbrt(np.linalg.det(m[:3, :3])))
    return m[:3, 3].copy(), Rotation.from_matrix(m[:3, :3] / s).as_quat(), s


def trs_to_matrix(t, q, s: float = 1.0) -> np.ndarray:
    """(translation (3,), quaternion xyzw (4,), scale) -> (4, 4)."""
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(np.asarray(q, np.float64)).as_matrix() * s
    m[:3, 3] = t
    return m


class _Buffer:
    """The GLB's binary chunk, built one 4-byte-aligned buffer view at a time."""

    def __init__(self) -> None:
        self.data = io.BytesIO()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, raw: bytes, target: int | None = None) -> int:
        pad = (-self.data.tell()) % 4
        self.data.write(b"\0" * pad)
        v = {"buffer": 0, "byteOffset": self.data.tell(), "byteLength": len(raw)}
        if target is not None:
            v["target"] = target
        self.data.write(raw)
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, arr: np.ndarray, kind: str, ctype: int, target: int | None = None,
                 minmax: bool = False, normalized: bool = False) -> int:
        dtype = {FLOAT: np.float32, UNSIGNED_SHORT: np.uint16, UNSIGNED_INT: np.uint32}[ctype]
        a = np.ascontiguousarray(arr, dtype=dtype)
        acc = {"bufferView": self.view(a.tobytes(), target), "componentType": ctype,
               "count": int(a.shape[0]), "type": kind}
        if normalized:
            acc["normalized"] = True
        if minmax:
            flat = a.reshape(a.shape[0], -1)
            acc["min"] = [float(x) if ctype == FLOAT else int(x) for x in flat.min(0)]
            acc["max"] = [float(x) if ctype == FLOAT else int(x) for x in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _column_major(m: np.ndarray) -> np.ndarray:
    """(N, 4, 4) row-major matrices -> (N, 16) in glTF's column-major order."""
    return np.asarray(m, np.float32).transpose(0, 2, 1).reshape(-1, 16)


def glb_bytes(mesh: SkinnedMesh, skel: Skeleton, clips: list[Clip] = (), name: str = "avatar",
              extras: dict | None = None) -> bytes:
    """The GLB file (bytes) of a skinned mesh, its skeleton and its clips."""
    from .skin import vertex_normals

    J = len(skel.names)
    v = np.asarray(mesh.vertices, np.float32)
    f = np.asarray(mesh.faces)
    if mesh.joints.shape != (len(v), 4) or mesh.weights.shape != (len(v), 4):
        raise ValueError(f"joints/weights must be (V, 4) = ({len(v)}, 4), got {mesh.joints.shape}, {mesh.weights.shape}")
    if int(mesh.joints.max(initial=0)) >= J or int(mesh.joints.min(initial=0)) < 0:
        raise ValueError(f"joint indices must lie in [0, {J}) for a skeleton of {J} joints")
    buf = _Buffer()
    attrs = {"POSITION": buf.accessor(v, "VEC3", FLOAT, ARRAY_BUFFER, minmax=True),
             "NORMAL": buf.accessor(vertex_normals(v, f).astype(np.float32), "VEC3", FLOAT, ARRAY_BUFFER)}
    if mesh.uv is not None:
        uv = np.asarray(mesh.uv, np.float32).copy()
        uv[:, 1] = 1.0 - uv[:, 1]  # glTF's texture origin is the top-left corner
        attrs["TEXCOORD_0"] = buf.accessor(uv, "VEC2", FLOAT, ARRAY_BUFFER)
    elif mesh.colors is not None:
        attrs["COLOR_0"] = buf.accessor(np.clip(mesh.colors, 0, 1), "VEC3", FLOAT, ARRAY_BUFFER)
    # glTF: joint slots with zero weight hold joint 0 (the Khronos validator warns otherwise)
    joints = np.where(np.asarray(mesh.weights) > 0, np.asarray(mesh.joints), 0)
    attrs["JOINTS_0"] = buf.accessor(joints, "VEC4", UNSIGNED_SHORT, ARRAY_BUFFER)
    w = np.asarray(mesh.weights, np.float32)
    attrs["WEIGHTS_0"] = buf.accessor(w / w.sum(1, keepdims=True), "VEC4", FLOAT, ARRAY_BUFFER)
    indices = buf.accessor(f.reshape(-1), "SCALAR", UNSIGNED_INT, ELEMENT_ARRAY_BUFFER, minmax=True)
    ibm = buf.accessor(_column_major(skel.inverse_bind), "MAT4", FLOAT)

    material = {"name": "albedo", "doubleSided": False,
                "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}}
    gltf: dict = {"asset": {"version": "2.0", "generator": "phorhum avatar"}}
    if mesh.uv is not None and mesh.texture_png is not None:
        img_view = buf.view(mesh.texture_png)
        gltf["images"] = [{"bufferView": img_view, "mimeType": "image/png"}]
        gltf["samplers"] = [{"magFilter": 9729, "minFilter": 9987, "wrapS": 33071, "wrapT": 33071}]
        gltf["textures"] = [{"sampler": 0, "source": 0}]
        material["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    gltf["materials"] = [material]
    gltf["meshes"] = [{"name": name, "primitives": [{"attributes": attrs, "indices": indices, "material": 0}]}]

    children: list[list[int]] = [[] for _ in range(J)]
    roots = []
    for j, p in enumerate(np.asarray(skel.parents)):
        (roots if p < 0 else children[int(p)]).append(j)
    first = 2  # joint j is node first + j
    t, q, s = skel.armature_translation, skel.armature_rotation, skel.armature_scale
    nodes = [{"name": name, "mesh": 0, "skin": 0},
             {"name": "armature", "translation": [float(x) for x in t], "rotation": [float(x) for x in q],
              "scale": [float(s)] * 3, "children": [first + r for r in roots]}]
    for j in range(J):
        jt, jq, js = matrix_to_trs(skel.local[j])
        if abs(js - 1.0) > 1e-4:
            raise ValueError(f"joint {skel.names[j]!r}: local transform is not rigid (scale {js:.5f})")
        node = {"name": skel.names[j], "translation": [float(x) for x in jt], "rotation": [float(x) for x in jq]}
        if children[j]:
            node["children"] = [first + c for c in children[j]]
        nodes.append(node)
    gltf["nodes"] = nodes
    gltf["skins"] = [{"name": "anny", "inverseBindMatrices": ibm, "skeleton": 1,
                      "joints": [first + j for j in range(J)]}]
    gltf["scenes"] = [{"nodes": [0, 1]}]
    gltf["scene"] = 0

    anims = []
    for clip in clips:
        T = len(clip.times)
        if clip.joint_rotations.shape != (T, J, 4):
            raise ValueError(f"clip {clip.name!r}: joint_rotations must be ({T}, {J}, 4), got {clip.joint_rotations.shape}")
        times = buf.accessor(np.asarray(clip.times, np.float32), "SCALAR", FLOAT, minmax=True)
        samplers, channels = [], []

        def channel(node: int, path: str, values: np.ndarray, kind: str) -> None:
            samplers.append({"input": times, "output": buf.accessor(values, kind, FLOAT), "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

        channel(1, "translation", clip.armature_translation, "VEC3")
        channel(1, "rotation", _continuous(clip.armature_rotation), "VEC4")
        for j in range(J):
            r = _continuous(clip.joint_rotations[:, j])
            if np.abs(r - r[:1]).max() > 1e-7:  # joints that never move need no channel
                channel(first + j, "rotation", r, "VEC4")
        anims.append({"name": clip.name, "samplers": samplers, "channels": channels, "extras": clip.meta})
    if anims:
        gltf["animations"] = anims
    if extras:
        gltf["extras"] = extras
    gltf["accessors"] = buf.accessors
    gltf["bufferViews"] = buf.views
    binary = buf.data.getvalue()
    binary += b"\0" * ((-len(binary)) % 4)
    gltf["buffers"] = [{"byteLength": len(binary)}]
    header = json.dumps(gltf, separators=(",", ":")).encode()
    header += b" " * ((-len(header)) % 4)
    total = 12 + 8 + len(header) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(header), 0x4E4F534A) + header
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def _continuous(q: np.ndarray) -> np.ndarray:
    """(T, 4) quaternions with signs flipped so that neighbours lie in the same hemisphere (the
    slerp between keys then takes the short way)."""
    q = np.asarray(q, np.float64).copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def write_glb(path: str | Path, data: bytes) -> Path:
    """Write GLB bytes atomically."""
    import os

    from ..io.atomic import mkstemp

    path = Path(path)
    fd, tmp = mkstemp(prefix=f".{path.stem}.", suffix=".glb", dir=path.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)
    return path


def read_skinned_glb(path: str | Path) -> dict:
    """Read back a GLB written here (or any single-skin glTF) with numpy: positions, joints,
    weights, inverse binds, the skin's joint nodes and each node's local matrix.

    Returns a dict: ``gltf`` (the JSON), ``vertices`` (V, 3), ``faces`` (F, 3), ``joints`` (V, 4),
    ``weights`` (V, 4), ``inverse_bind`` (J, 4, 4), ``joint_nodes`` (J,), ``local`` (N, 4, 4),
    ``parents`` (N,) node parents (-1 at scene roots).
    """
    raw = Path(path).read_bytes()
    magic, version, _ = struct.unpack_from("<III", raw, 0)
    if magic != 0x46546C67 or version != 2:
        raise ValueError(f"{path}: not a glTF 2.0 binary")
    jlen, _ = struct.unpack_from("<II", raw, 12)
    gltf = json.loads(raw[20:20 + jlen])
    blen, _ = struct.unpack_from("<II", raw, 20 + jlen)
    binary = raw[28 + jlen:28 + jlen + blen]

    def acc(i: int) -> np.ndarray:
        a = gltf["accessors"][i]
        bv = gltf["bufferViews"][a["bufferView"]]
        dt = {FLOAT: np.float32, UNSIGNED_SHORT: np.uint16, UNSIGNED_INT: np.uint32}[a["componentType"]]
        n = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a["type"]]
        off = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
        return np.frombuffer(binary, dt, a["count"] * n, off).reshape(a["count"], n)

    prim = gltf["meshes"][0]["primitives"][0]
    skin = gltf["skins"][0]
    nodes = gltf["nodes"]
    local = np.stack([np.asarray(n["matrix"], np.float64).reshape(4, 4).T if "matrix" in n else
                      trs_to_matrix(n.get("translation", [0, 0, 0]), n.get("rotation", [0, 0, 0, 1]),
                                    n.get("scale", [1, 1, 1])[0]) for n in nodes])
    parents = -np.ones(len(nodes), int)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parents[c] = i
    return {"gltf": gltf, "vertices": acc(prim["attributes"]["POSITION"]).astype(np.float64),
            "faces": acc(prim["indices"]).reshape(-1, 3).astype(np.int64),
            "joints": acc(prim["attributes"]["JOINTS_0"]).astype(np.int64),
            "weights": acc(prim["attributes"]["WEIGHTS_0"]).astype(np.float64),
            "inverse_bind": acc(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64),
            "joint_nodes": np.asarray(skin["joints"]), "local": local, "parents": parents,
            "accessor": acc}


def node_world(local: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(N, 4, 4) world matrices of nodes from their local matrices and parents (-1: root)."""
    world = np.zeros_like(local)
    done = np.zeros(len(local), bool)

    def get(i: int) -> np.ndarray:
        if not done[i]:
            world[i] = local[i] if parents[i] < 0 else get(parents[i]) @ local[i]
            done[i] = True
        return world[i]

    for i in range(len(local)):
        get(i)
    return world

