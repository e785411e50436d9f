"""The Anny body, posed and placed in phorhum's camera frame, differentiable in torch.

One wrapper over ``anny.Anny`` for everything in phorhum that needs a body: the fitter, the
synth body record, metrics. Anny's default pose convention (``local-ref``) rotates each bone in
world-aligned axes about its head; the rest pose is an A-pose, Z up, +X the person's left, face
toward -Y. A body is placed in the camera frame rigidly: ``x_cam = R @ x_anny + t`` (the same
convention as ``synth.scene.Placement``).

Skinning: Anny's own forward skins with Warp kernels whose backward pass is slow on the CPU
(~0.1 s per call here); the fitter calls the body hundreds of times, so this module takes
Anny's rest model and forward kinematics (cheap, differentiable) and applies the linear blend
skinning itself in torch, with Anny's own 9-influence weights. ``test_model`` checks it against
``anny.Anny.forward`` to 1e-5 m.
"""
from __future__ import annotations

import logging
import os
import threading
from dataclasses import dataclass

import numpy as np
import torch

from ..io.native import init_warp
from .constants import ANNY_TO_CAMERA, KEYPOINTS, PHENOTYPES

log = logging.getLogger(__name__)

_lock = threading.Lock()
_cache: dict[str, "AnnyBody"] = {}


@dataclass
class BodyOutput:
    """A posed, placed body (batch B)."""

    vertices: torch.Tensor
    """(B, V, 3) camera frame, metres."""
    keypoints: torch.Tensor
    """(B, K, 3) camera frame, in the order of KEYPOINTS."""
    joints: torch.Tensor
    """(B, J, 3) bone heads in the camera frame (Anny's bone order)."""


class AnnyBody:
    """Anny with its keypoint regressor, callable with plain tensors.

    Build it through :func:`get_body` (one per process: Anny's construction takes ~0.1 s once
    its cache exists, ~3 min the first time on a machine).
    """

    def __init__(self, device: str | torch.device = "cpu") -> None:
        os.environ.setdefault("ANNY_CACHE_DIR", os.path.expanduser("~/.cache/anny"))
        from phorhum_cli.body.deps import import_anny

        cache = os.environ["ANNY_CACHE_DIR"]
        if not os.path.isdir(cache) or not any(f.endswith(".safetensors") for _, _, fs in os.walk(cache) for f in fs):
            init_warp()  # the first construction builds Anny's cache and may use Warp: quietly
        anny = import_anny()
        from anny.keypoints import KeypointsRegressor

        self.device = torch.device(device)
        # Anny's torch skinning, not its default Warp one: this class skins with its own blend
        # (_skin) and only reads Anny's rest model and bone transforms, and the Warp skinning's
        # import and start-up (~0.7 s of Anny's 0.75 s construction, pure-Python builtins
        # registration) then stay off the body fit's path; the body field imports Warp itself
        # for its closest-point kernel (field._kernel).
        self.model = anny.Anny(skinning_method="lbs").to(dtype=torch.float32, device=self.device)
        self.bone_labels: list[str] = list(self.model.bone_labels)
        self.bone_index = {n: i for i, n in enumerate(self.bone_labels)}
        self.faces = self.model.faces.cpu().numpy().astype(np.int64)
        if tuple(self.model.phenotype_labels) != PHENOTYPES:
            raise RuntimeError(f"Anny's phenotype labels changed: {self.model.phenotype_labels}")
        reg = KeypointsRegressor.coco(self.model)
        if tuple(reg.labels) != KEYPOINTS:
            raise RuntimeError(f"Anny's keypoint labels changed: {reg.labels}")
        self.kp_weights = reg.regression_weights.to(self.device, torch.float32)  # (K, V) dense
        self.lbs_weights = self.model.vertex_bone_weights.to(self.device, torch.float32)  # (V, 9)
        self.lbs_indices = self.model.vertex_bone_indices.to(self.device).long()  # (V, 9)
        self.n_vertices = int(self.lbs_weights.shape[0])
        self.lbs_dense = torch.zeros(self.n_vertices, len(self.bone_labels), device=self.device).scatter_add_(
            1, self.lbs_indices, self.lbs_weights)  # (V, J): the skinning weights as one matrix
        self._subset_key: int | None = None
        self._subset_shapes: tuple[torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------ building blocks
    def phenotype_tensor(self, phenotype: dict | torch.Tensor, batch: int = 1) -> torch.Tensor:
        """(B, 6) phenotype values from a dict of floats/(B,) tensors or a (B, 6) tensor."""
        if isinstance(phenotype, torch.Tensor):
            return phenotype.to(self.device, torch.float32).reshape(-1, len(PHENOTYPES))
        cols = []
        for k in PHENOTYPES:
            v = phenotype.get(k, 0.5)
            v = v if isinstance(v, torch.Tensor) else torch.tensor(float(v))
            cols.append(v.to(self.device, torch.float32).reshape(-1).expand(batch))
        return torch.stack(cols, dim=1)  # (B, 6)

    def pose_matrices(self, rotvecs: dict[str, torch.Tensor | np.ndarray | list], batch: int = 1) -> torch.Tensor:
        """Anny pose parameters (B, bones, 4, 4) from per-bone rotation vectors (radians,
        world-aligned axes of the body frame); bones not named stay at rest."""
        from phorhum_cli.body.deps import import_roma

        roma = import_roma()

        P = torch.eye(4, device=self.device).repeat(batch, len(self.bone_labels), 1, 1)  # (B, J, 4, 4)
        for name, rv in rotvecs.items():
            if name not in self.bone_index:
                raise KeyError(f"Anny has no bone {name!r}")
            r = rv if isinstance(rv, torch.Tensor) else torch.tensor(np.asarray(rv, np.float32))
            r = r.to(self.device, torch.float32).reshape(-1, 3).expand(batch, 3)
            P[:, self.bone_index[name], :3, :3] = roma.rotvec_to_rotmat(r)
        return P

    def rest(self, phenotype: torch.Tensor, vertex_subset: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Anny's rest model of phenotype (B, 6): {'rest_vertices': (B, V, 3), 'rest_bone_poses':
        (B, J, 4, 4), ...}. Compute it once where the phenotype stays fixed (:meth:`pose_rest`).

        ``vertex_subset`` (S,) long: 'rest_vertices' holds only those vertices (B, S, 3) and
        'vertex_subset' is set, so :meth:`pose_rest` skins just them. Anny's own
        ``get_rest_model`` always blends all 13,718 vertices (136 blendshapes); a fit that reads
        a few hundred of them spends most of its forward and backward there."""
        m = self.model
        ph = {k: phenotype[:, i] for i, k in enumerate(PHENOTYPES)}
        inputs = m.get_tensor_inputs(None, ph, None, None)
        coeffs = m._get_phenotype_blendshape_coefficients(*inputs[1:])  # (B, N) blendshape weights
        if m.bone_orientation != "cached":
            return m.get_rest_model(coeffs)
        from anny.skinning import skinning

        from phorhum_cli.body.deps import import_roma, rigid_homogeneous

        roma = import_roma()
        # Anny's _get_cached_rest_model, with the vertex blend restricted to the subset, and the
        # bone poses built without roma.Rigid (rigid_homogeneous says why)
        if vertex_subset is None:
            rest_vertices = m.get_rest_vertices(coeffs)
        heads = skinning.apply_linear_blendshape(m.template_bone_heads, m.bone_heads_blendshapes, coeffs)
        M = m.bone_template_orientation_matrices[None] + torch.einsum(
            "ba,akij->bkij", coeffs, m.bone_orientation_blendshapes)
        orient = roma.special_procrustes(M)
        if m.rest_orientation_refiner is not None:
            orient = m.rest_orientation_refiner(orient, heads)
        poses = rigid_homogeneous(orient, heads)
        if m.root_identity_orientation:
            poses[:, 0, :3, :3] = torch.eye(3, device=poses.device, dtype=poses.dtype)
        if vertex_subset is not None:  # (the blends in the order they always ran: the same float sums)
            key = hash(vertex_subset.cpu().numpy().tobytes())  # the subset's values, not its address
            if self._subset_key != key:
                self._subset_key = key
                self._subset_shapes = (m.template_vertices[vertex_subset],
                                       m.blendshapes[:, vertex_subset].contiguous())
            template, shapes = self._subset_shapes
            rest_vertices = skinning.apply_linear_blendshape(template, shapes, coeffs)
        rest = {"rest_vertices": rest_vertices, "rest_bone_heads": heads, "rest_bone_poses": poses}
        if vertex_subset is not None:
            rest["vertex_subset"] = vertex_subset
        return rest

    def forward(self, phenotype: torch.Tensor, pose: torch.Tensor, rotation: torch.Tensor,
                translation: torch.Tensor, vertex_subset: torch.Tensor | None = None) -> BodyOutput:
        """Posed body in the camera frame.

        phenotype (B, 6) in [0, 1]; pose (B, J, 4, 4) Anny pose parameters; rotation (B, 3, 3)
        and translation (B, 3): x_cam = R @ x_anny + t. ``vertex_subset`` (S,) long: skin only
        these vertices (``vertices`` is then (B, S, 3)); keypoints always use all they need.
        """
        return self.pose_rest(self.rest(phenotype), pose, rotation, translation, vertex_subset)

    def pose_rest(self, rest: dict[str, torch.Tensor], pose: torch.Tensor, rotation: torch.Tensor,
                  translation: torch.Tensor, vertex_subset: torch.Tensor | None = None,
                  keypoints: bool = True) -> BodyOutput:
        """:meth:`forward` from a precomputed :meth:`rest` model. ``keypoints=False`` skins only
        ``vertex_subset`` (``keypoints`` is then empty (B, 0, 3)): the cheap path for a fit
        against vertices alone."""
        transforms, bone_poses = self.model.get_bone_transforms(pose, rest["rest_bone_poses"])  # (B, J, 4, 4) each
        rest_v = rest["rest_vertices"].expand(pose.shape[0], -1, -1)  # (B, V or S, 3)
        if "vertex_subset" in rest:  # a subset rest model: its vertices only
            if keypoints or vertex_subset is not None:
                raise ValueError("a subset rest model skins its own vertices only (keypoints=False, no vertex_subset)")
            verts = self._skin(rest_v, transforms, None, rest["vertex_subset"])
            kps = verts.new_zeros(verts.shape[0], 0, 3)
        elif keypoints:
            verts = self._skin(rest_v, transforms, None)  # (B, V, 3) anny frame
            kps = torch.einsum("kv,bvd->bkd", self.kp_weights, verts)  # (B, K, 3)
            if vertex_subset is not None:
                verts = verts[:, vertex_subset]
        else:
            verts = self._skin(rest_v, transforms, vertex_subset)
            kps = verts.new_zeros(verts.shape[0], 0, 3)
        joints = bone_poses[:, :, :3, 3]  # (B, J, 3)
        R, t = rotation, translation[:, None, :]

        def place(x: torch.Tensor) -> torch.Tensor:
            return x @ R.transpose(1, 2) + t

        return BodyOutput(vertices=place(verts), keypoints=place(kps), joints=place(joints))

    def _skin(self, rest_v: torch.Tensor, transforms: torch.Tensor, subset: torch.Tensor | None,
              weights_of: torch.Tensor | None = None) -> torch.Tensor:
        """Linear blend skinning: rest (B, V, 3), bone transforms (B, J, 4, 4) -> (B, V, 3).

        ``subset`` (S,): skin only those rows of rest_v; ``weights_of`` (S,): rest_v already
        holds just those vertices. The blend is one (V, J) @ (J, 12) matmul with Anny's weights
        as a dense matrix: 5x faster than gathering each vertex's 9 bone matrices (2.2 vs 10.4
        ms for 13,718 vertices on one core) and the same to 1e-7 m."""
        if subset is not None:
            rest_v, weights_of = rest_v[:, subset], subset
        W = self.lbs_dense if weights_of is None else self.lbs_dense[weights_of]  # (S, J)
        B, J = transforms.shape[:2]
        Tw = (W @ transforms[:, :, :3, :].reshape(B, J, 12)).reshape(B, W.shape[0], 3, 4)  # (B, S, 3, 4)
        return (Tw[..., :3] * rest_v[..., None, :]).sum(-1) + Tw[..., 3]  # elementwise: no (B*S) tiny matmuls

    def posed(self, params) -> BodyOutput:
        """The posed, placed body of a :class:`~phorhum_cli.body.params.BodyParams` (batch 1)."""
        with torch.no_grad():
            return self.forward(self.phenotype_tensor(params.phenotype), self.pose_matrices(params.bone_rotvecs),
                                torch.as_tensor(np.asarray(params.rotation), dtype=torch.float32)[None],
                                torch.as_tensor(np.asarray(params.translation), dtype=torch.float32)[None])

    def mesh(self, params) -> np.ndarray:
        """Camera-frame vertices (V, 3) float64 of a BodyParams."""
        return self.posed(params).vertices[0].double().cpu().numpy()

    def keypoints(self, params) -> np.ndarray:
        """Camera-frame keypoints (K, 3) float64 of a BodyParams, in the order of KEYPOINTS."""
        return self.posed(params).keypoints[0].double().cpu().numpy()


def get_body(device: str | torch.device = "cpu") -> AnnyBody:
    """The process's AnnyBody for ``device`` (built once)."""
    key = str(torch.device(device))
    with _lock:
        if key not in _cache:
            _cache[key] = AnnyBody(device)
        return _cache[key]
