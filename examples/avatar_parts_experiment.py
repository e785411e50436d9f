"""Experiment (issue 15, not wired into `rig`): split a reconstruction into closed body-part meshes
before skinning, so raised arms do not drag a web of fused cloth off the torso.

    PYOPENGL_PLATFORM=egl python examples/avatar_parts_experiment.py RESULT_DIR OUT.png

Each part P (left arm, right arm, the rest) is marching-cubed from max(s_M(x), g_P(x)): s_M is
the signed distance to the reconstructed mesh (no network needed), g_P = (d_P - d_other) / 2 the
distance to the boundary of the region of space nearer to P's fitted-body surface than to the
rest of the body. Their union is the reconstruction; where an arm touched the torso each side now
has its own closed surface. Each part takes weights only from its own body part. The picture:
photo pose, A-pose, walk, each front and side.
"""
import os, sys, time, numpy as np
os.environ.setdefault('ANNY_CACHE_DIR', os.path.expanduser('~/.cache/anny'))
import torch
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes
from phorhum_cli.body.model import get_body
from phorhum_cli.body.field import BodySDF
from phorhum_cli.avatar.rig import body_vertices, skinning_matrices, canonical_placement
from phorhum_cli.avatar.skin import vertex_normals, weld, dense_weights, transfer_weights, top_influences, skin
from phorhum_cli.avatar.render import render_view
from phorhum_cli.avatar.pose import walk_pose
from PIL import Image
t0 = time.time()
from phorhum_cli.avatar.rig import rig_result
body = get_body(); av = rig_result(sys.argv[1], body, textured=False)
kin = av.kinematics; names = kin.names; parents = kin.parents
def desc(root):
    s={names.index(root)}; ch=True
    while ch:
        ch=False
        for j,p in enumerate(parents):
            if p in s and j not in s: s.add(j); ch=True
    return sorted(s)
W, T = kin.bone_poses([av.photo_pose]); M = av.placement
bv = body_vertices(kin, T[0], body) @ M[:3, :3].T + M[:3, 3]
bw = dense_weights(body.lbs_indices.numpy(), body.lbs_weights.numpy(), len(names))
lab = np.zeros(len(bv), int)
for g, r in ((1, 'upperarm01.L'), (2, 'upperarm01.R')):
    lab[bw[:, desc(r)].sum(1) > 0.5] = g
bf = body.faces; flab = np.array([np.bincount(lab[f], minlength=3).argmax() for f in bf])
zero = lambda v: np.zeros_like(v)
part_sdf = [BodySDF(bv, bf[flab == g], zero(bv), max_dist=0.6) for g in range(3)]
other_sdf = [BodySDF(bv, bf[flab != g], zero(bv), max_dist=0.6) for g in range(3)]
mv, mf = av.vertices, av.faces
inv, n = weld(mv); wv = np.zeros((n, 3)); wv[inv] = mv; wf = inv[mf]
colw = np.zeros((n, 3)); colw[inv] = av.colors if av.colors is not None else 0.7
mesh_sdf = BodySDF(wv, wf, zero(wv), max_dist=0.6)
lo, hi = wv.min(0) - 0.03, wv.max(0) + 0.03
h = 0.008
axes = [np.arange(lo[i], hi[i] + h, h) for i in range(3)]
G = np.stack(np.meshgrid(*axes, indexing='ij'), -1).reshape(-1, 3)
print("grid", [len(a) for a in axes], len(G))
sM = mesh_sdf.distance(G)
def udist(sdf, p):
    c, _, _, _, hit = sdf.closest(p); return np.where(hit, np.linalg.norm(p - c, axis=1), 0.6)
parts = []
for g in range(3):
    near = sM < 0.05
    gP = np.full(len(G), 0.3, np.float32)
    gP[near] = 0.5 * (udist(part_sdf[g], G[near]) - udist(other_sdf[g], G[near]))
    sdf = np.maximum(sM, gP).reshape([len(a) for a in axes])
    v, f, _, _ = marching_cubes(sdf, 0.0, spacing=(h, h, h))
    v = v + lo
    f = f[:, ::-1].copy()  # outward normals
    parts.append((v, f))
    print("part", g, len(v), len(f))
print("parts", time.time() - t0)
# rig each part and pose
tree = cKDTree(wv)
pa = {}  # Anny's zero pose: the A-pose
Wt, Tt = kin.bone_poses([pa, walk_pose(0.25)])
allf, allc, off = [], [], 0
posed = {"photo": [], "a": [], "walk": []}
for g, (v, f) in enumerate(parts):
    sel = lab == g
    keep = sel[bf].all(1); remap = -np.ones(len(bv), int); remap[sel] = np.arange(sel.sum())
    tr = transfer_weights(v, f, bv[sel], remap[bf[keep]], bw[sel])
    idx, w = top_influences(tr.weights, 4)
    c = colw[tree.query(v)[1]]
    for key, i in (("a", 0), ("walk", 1)):
        Mp = canonical_placement(av, Wt[i], Tt[i], body)
        posed[key].append(skin(v, idx, w, skinning_matrices(av, Wt[i], Mp)))
    posed["photo"].append(v)
    allf.append(f + off); allc.append(c); off += len(v)
F = np.concatenate(allf); C = np.concatenate(allc)
row = []
for key in ("photo", "a", "walk"):
    V = np.concatenate(posed[key])
    row += [render_view(V, F, C, view, 320) for view in ("front", "side")]
Image.fromarray(np.concatenate(row, 1)).save(sys.argv[2])
print("done", time.time() - t0)
