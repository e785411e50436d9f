"""Cut the surface where an arm is fused to the body, and close both sides.

A reconstruction from one photo fuses what touches in the photo: a hoodie's sleeves that lie
against its sides from the armpit to the hip become one surface with the torso. Skinned as it
is, raising the arms stretches that surface into a web under each arm, whatever the weights.

The cut follows the fitted body: every surface vertex takes the part (left arm, right arm, the
rest) of the body vertex nearest to it in position and normal (the same search as the weight
transfer); faces take their vertices' majority, and stray islands join their surroundings.
Where an arm face meets a face of another part more than ``keep_radius`` from that arm's
shoulder joint, the surface is cut: the vertices along the cut are duplicated, one copy per
side, so the two sides no longer share an edge and each takes weights from its own body part.
Near the shoulder the surface stays whole, so the weights still blend there. The hole each side
leaves is closed by a membrane (rings of quads toward its centre, placed where their Laplacian
vanishes; a slit, a crease cut from end to end, stays open on both sides); in the photo pose
both caps lie inside the fused
volume, where no one sees them, and they come out with the arm as its inner side and with the
torso as its flank.

Vertices are duplicated (same UV); only the cut line's own vertices move, along the
reconstructed surface, so that the line is smooth rather than a saw-tooth of mesh edges
(``straighten_rounds``; 0 keeps the photo pose the reconstruction bit for bit). The caps are
the only new surface.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ARM_ROOTS: tuple[str, ...] = ("upperarm01.L", "upperarm01.R")
"""Bones whose descendants form the parts that can be cut off the rest (label i + 1)."""


@dataclass(frozen=True)
class CutConfig:
    """Whether and where fused arms are cut."""

    enabled: bool = True
    keep_radius: float = 0.04
    """Within this distance (m of the real body) of the fitted body's own seam between an arm
    and the rest (the ring around the shoulder and through the armpit where Anny's arm weights
    fall below one half) the surface is never cut: shoulder and armpit stay joined and stretch
    like skin. A fused sleeve's crease elsewhere is cut up to there."""
    normal_weight: float = 0.05
    """Metres one unit of normal difference counts as in the part search (SkinConfig's)."""
    label_smoothing: int = 3
    """Rounds of a neighbour majority filter on the vertices' part labels (a smoother cut line)."""
    cap_rings: int = 4
    """Rings of quads each cap has at most (avatar.cut.cap_patch; a small rim gets fewer)."""
    straighten_rounds: int = 10
    """Rounds of smoothing of the cut line along the surface (avatar.cut.straighten_cut; 0: the
    line keeps the mesh's saw-tooth edges and the photo pose is the input bit for bit)."""
    rigid_ramp: float = 0.05
    """Beyond ``keep_radius`` of that seam each part's weights fade out the other parts' bones
    over this distance (m): smoothed weights would drag a cut arm's inner side (its cap) back
    toward the torso like a web."""

    def __post_init__(self) -> None:
        if not self.keep_radius > 0:
            raise ValueError(f"keep_radius must be > 0, got {self.keep_radius}")


@dataclass
class Cut:
    """A surface after the cut. ``V``: its vertices (UV seams kept apart), ``U``: welded."""

    vertices: np.ndarray
    """(V, 3) float64."""
    faces: np.ndarray
    """(F, 3) int64; the caps are the last ``stats['cap_faces']`` faces."""
    source: np.ndarray
    """(V,) int64: the input vertex each vertex copies (a cap centre: one of its rim's)."""
    cap: np.ndarray
    """(V,) int64: the cap a vertex belongs to (its rim copies, inner rings, then its centre), -1 for the
    input's surface (caps have no place in the input's UV atlas)."""
    welded: np.ndarray
    """(V,) int64: welded index; the two sides of a cut are different welded vertices."""
    welded_vertices: np.ndarray
    """(U, 3) float64."""
    welded_labels: np.ndarray
    """(U,) int64: body part of each welded vertex (0 the rest, i + 1 ARM_ROOTS[i])."""
    stats: dict = field(default_factory=dict)


def body_part_labels(names: list[str], parents, body_weights: np.ndarray) -> np.ndarray:
    """(B,) int64: 0, or i + 1 where the bones below ARM_ROOTS[i] carry over half a body
    vertex's weight. ``body_weights`` (B, J) dense."""
    lab = np.zeros(len(body_weights), np.int64)
    for g, bones in enumerate(part_bones(names, parents)[1:], start=1):
        lab[body_weights[:, bones].sum(1) > 0.5] = g
    return lab


def _smooth_labels(vl: np.ndarray, wf: np.ndarray, n: int, n_labels: int, rounds: int) -> np.ndarray:
    """Majority filter over each vertex and its mesh neighbours, ``rounds`` times: the nearest
    body part flickers along a crease, which would make the cut line zig-zag."""
    if rounds <= 0:
        return vl
    from .skin import adjacency

    A, deg = adjacency(wf, n)  # row-normalised: votes are counts / degree, the same argmax
    self_vote = 1.0 / np.maximum(deg, 1)[:, None]
    for _ in range(rounds):
        oh = (vl[:, None] == np.arange(n_labels)).astype(np.float64)  # (n, labels)
        votes = A @ oh + oh * self_vote
        vl = np.argmax(votes + 1e-3 * self_vote * oh, axis=1)  # ties keep the label
    return vl


def _face_labels(vl: np.ndarray, wf: np.ndarray) -> np.ndarray:
    """Majority label of each face's three vertices (the first vertex's on a three-way tie)."""
    a, b, c = vl[wf[:, 0]], vl[wf[:, 1]], vl[wf[:, 2]]
    return np.where((a == b) | (a == c), a, np.where(b == c, b, a))


def _edges(wf: np.ndarray):
    """Undirected edges of the face corners: (edge id per (face, corner) (F, 3), edge vertex
    pairs (E, 2), faces per edge (E,))."""
    e = np.stack([wf, np.roll(wf, -1, axis=1)], -1).reshape(-1, 2)  # corner k -> k+1
    key = np.sort(e, axis=1)
    n = int(key.max()) + 1
    uk, inv, count = np.unique(key[:, 0] * n + key[:, 1], return_inverse=True, return_counts=True)
    return inv.reshape(-1, 3), np.stack([uk // n, uk % n], 1), count


def _edge_faces(eid: np.ndarray, count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The manifold edges (ids (M,)) and their two faces (M, 2)."""
    F = len(eid)
    order = np.argsort(eid.ravel(), kind="stable")
    face_of = np.repeat(np.arange(F), 3)[order]
    e_sorted = eid.ravel()[order]
    man = np.flatnonzero(count == 2)
    start = np.searchsorted(e_sorted, man)
    return man, np.stack([face_of[start], face_of[start + 1]], 1)


def _clean_islands(fl: np.ndarray, eid: np.ndarray, count: np.ndarray, n_labels: int) -> np.ndarray:
    """Each arm label keeps its largest connected patch; other patches join the part around them."""
    import scipy.sparse as sp

    F = len(fl)
    _, pairs = _edge_faces(eid, count)
    fl = fl.copy()
    for _ in range(2):  # arms first, then the rest's islands (which may border either arm)
        same = fl[pairs[:, 0]] == fl[pairs[:, 1]]
        p = pairs[same]
        G = sp.coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(F, F))
        _, comp = sp.csgraph.connected_components(G, directed=False)
        for g in range(n_labels):
            idx = np.flatnonzero(fl == g)
            if not len(idx):
                continue
            sizes = np.bincount(comp[idx])
            big = int(np.argmax(sizes))
            stray = idx[comp[idx] != big]
            if not len(stray):
                continue
            if g > 0:
                fl[stray] = 0
            else:  # a patch of the rest on an arm belongs to that arm
                is_stray = np.zeros(F, bool)
                is_stray[stray] = True
                border = pairs[is_stray[pairs[:, 0]] ^ is_stray[pairs[:, 1]]]
                other = np.where(is_stray[border[:, 0]], fl[border[:, 1]], fl[border[:, 0]])
                comp_of = np.where(is_stray[border[:, 0]], comp[border[:, 0]], comp[border[:, 1]])
                for c in np.unique(comp[stray]):
                    nb = other[comp_of == c]
                    nb = nb[nb > 0]
                    if len(nb):
                        fl[stray[comp[stray] == c]] = np.bincount(nb).argmax()
    return fl


def _loops(wf: np.ndarray) -> list[list[int]]:
    """Boundary loops of a triangle mesh, each in the direction its faces traverse it."""
    e = np.stack([wf, np.roll(wf, -1, axis=1)], -1).reshape(-1, 2)
    # an edge lies on the boundary when no face runs it the other way (vectorised: the Python
    # walk below then only sees the few boundary edges, not all 3F)
    n = int(e.max()) + 1 if len(e) else 1
    fwd = e[:, 0] * n + e[:, 1]
    rev = e[:, 1] * n + e[:, 0]
    bnd = e[~np.isin(rev, fwd)]
    nxt: dict[int, list[int]] = {}
    for a, b in bnd.tolist():
        nxt.setdefault(a, []).append(b)
    loops = []
    while nxt:
        a0 = next(iter(nxt))
        loop, a = [a0], a0
        while True:
            bs = nxt.get(a)
            if not bs:
                break
            b = bs.pop()
            if not bs:
                del nxt[a]
            if b == a0:
                break
            loop.append(b)
            a = b
            if len(loop) > len(e):
                break
        if len(loop) >= 3:
            loops.append(loop)
    return loops



def _rim_runs(loop: list[int], side: np.ndarray) -> list[list[int]]:
    """Split a boundary loop into the rims to close: runs of one side, ending at shared vertices
    (side -1, kept as both runs' end points) or where the side changes.

    A crease cut along its whole length is a slit, not a hole: its loop runs down one side and
    back up the other, and closing it whole would sew the arm to the torso again (a web). The
    caller closes only runs between two shared vertices (a hole's rim) and whole loops; a run
    that ends where the side changes is one side of a slit and is left open."""
    lp = np.asarray(loop, np.int64)
    s = side[lp]
    shared = np.flatnonzero(s < 0)
    change = np.flatnonzero(s != np.roll(s, 1))
    if len(shared) == 0 and len(change) == 0:
        return [lp.tolist()]
    r = np.roll(lp, -int(shared[0] if len(shared) else change[0]))
    polys, cur = [], [int(r[0])]
    for w in r[1:].tolist() + [int(r[0])]:  # back to the start: it closes the last run
        sw, cs = int(side[w]), int(side[cur].max())
        if sw < 0:
            polys.append(cur + [w])
            cur = [w]
        elif cs >= 0 and sw != cs:
            polys.append(cur)
            cur = [w]
        else:
            cur.append(w)
    return polys


def cut_fused_arms(vertices: np.ndarray, faces: np.ndarray, welded: np.ndarray, n_welded: int,
                   body_vertices: np.ndarray, body_faces: np.ndarray, body_labels: np.ndarray,
                   scale: float = 1.0, cfg: CutConfig = CutConfig()) -> Cut:
    """Cut the surface (V0, 3) / (F0, 3) (``welded`` (V0,) -> [0, n_welded)) where an arm is
    fused to another part. Body vertices (B, 3), faces, labels (B,) (``body_part_labels``) in the
    same frame and pose; ``scale`` the frame's metres per real metre (the depth normalisation)."""
    from scipy.spatial import cKDTree

    from .skin import vertex_normals

    v0 = np.asarray(vertices, np.float64)
    f0 = np.asarray(faces, np.int64)
    inv = np.asarray(welded, np.int64)
    wv = np.zeros((n_welded, 3))
    wv[inv] = v0
    wf = inv[f0]
    n_labels = len(ARM_ROOTS) + 1

    lam = cfg.normal_weight * scale
    bn = vertex_normals(body_vertices, body_faces)
    tree = cKDTree(np.concatenate([body_vertices, lam * bn], 1))
    _, near = tree.query(np.concatenate([wv, lam * vertex_normals(wv, wf)], 1), k=1)
    vl = _smooth_labels(np.asarray(body_labels, np.int64)[near], wf, n_welded, n_labels, cfg.label_smoothing)
    fl = _face_labels(vl, wf)
    eid, edges, count = _edges(wf)
    fl = _clean_islands(fl, eid, count, n_labels)

    # label-boundary edges and the cut ones among them
    E = len(edges)
    man, pairs = _edge_faces(eid, count)
    lab_a = np.full(E, -1)
    lab_b = np.full(E, -1)
    lab_a[man], lab_b[man] = fl[pairs[:, 0]], fl[pairs[:, 1]]
    boundary = (lab_a >= 0) & (lab_b >= 0) & (lab_a != lab_b)
    mid = wv[edges].mean(1)
    far = np.ones(E, bool)
    seams = part_seams(body_vertices, body_faces, body_labels)
    for g, ring in enumerate(seams, start=1):
        touches = boundary & ((lab_a == g) | (lab_b == g))
        if len(ring) and touches.any():
            d = cKDTree(ring).query(mid[touches], k=1)[0]
            far[touches] = d > cfg.keep_radius * scale
    cut_edge = boundary & far
    per_v_boundary = np.bincount(edges[boundary].ravel(), minlength=n_welded)
    per_v_cut = np.bincount(edges[cut_edge].ravel(), minlength=n_welded)
    split = (per_v_cut > 0) & (per_v_cut == per_v_boundary)  # ends of a cut stay shared
    corner_w = wf.ravel()
    corner_lab = np.repeat(fl, 3)
    votes = np.zeros((n_welded, n_labels), np.int64)
    np.add.at(votes, (corner_w, corner_lab), 1)
    # a pinch: an arm's faces and the torso's meet at one vertex and share no edge (the two
    # surfaces touch there); no boundary edge is cut, but the vertex must still come apart
    pinch = np.flatnonzero(((votes > 0).sum(1) > 1) & (per_v_boundary == 0))
    if len(pinch):
        far_v = np.ones(len(pinch), bool)
        for g, ring in enumerate(seams, start=1):
            mine = votes[pinch, g] > 0
            if len(ring) and mine.any():
                far_v[mine] &= cKDTree(ring).query(wv[pinch[mine]], k=1)[0] > cfg.keep_radius * scale
        split[pinch[far_v]] = True

    line = {}
    if cfg.straighten_rounds and cut_edge.any():
        wv, line = straighten_cut(wv, wf, edges[cut_edge], split, cfg.straighten_rounds)

    # duplicate the split vertices for every side but the lowest label around them
    F0 = len(f0)
    home = np.full(n_welded, n_labels)
    np.minimum.at(home, corner_w, corner_lab)
    moved = split[corner_w] & (corner_lab != home[corner_w])
    wkey = corner_w[moved] * n_labels + corner_lab[moved]
    wu, wnew = np.unique(wkey, return_inverse=True)
    new_wf = corner_w.copy()
    new_wf[moved] = n_welded + wnew
    okey = f0.ravel()[moved] * n_labels + corner_lab[moved]
    ou, onew = np.unique(okey, return_inverse=True)
    new_f = f0.ravel().copy()
    new_f[moved] = len(v0) + onew
    src = np.concatenate([np.arange(len(v0)), ou // n_labels])
    welded2 = np.concatenate([inv, np.zeros(len(ou), np.int64)])
    welded2[len(v0) + onew] = n_welded + wnew
    wv2 = np.concatenate([wv, wv[wu // n_labels]])
    wl2 = np.concatenate([vl, wu % n_labels])
    # an unsplit vertex moves with the faces around it: their majority label, not its own
    # (a lone vertex the label filter left as torso amid arm faces would string the two together)
    wl2[:n_welded] = np.where(votes.max(1) > 0, votes.argmax(1), vl)
    wl2[:n_welded][split] = home[split]
    side = np.full(len(wv2), -1)  # -1: shared by both sides (not split)
    side[:n_welded][split] = home[split]
    side[n_welded:] = wu % n_labels
    new_wf = new_wf.reshape(-1, 3)
    new_f = new_f.reshape(-1, 3)

    # close each side's rim: runs of one side between shared vertices (or side changes)
    any_unwelded = np.zeros(len(wv2), np.int64)
    any_unwelded[welded2] = np.arange(len(welded2))
    cap_v, cap_src, cap_w, cap_f, cap_lab = [], [], [], [], []
    n_v, n_w = len(src), len(wv2)
    n_slits = 0
    for loop in (_loops(new_wf) if cut_edge.any() else []):
        s = side[loop]
        if (s < 0).all():
            continue  # a hole the input already had, not one the cut made
        polys = _rim_runs(loop, side)
        for poly in polys:
            if len(poly) < 3 or (side[poly] < 0).all():
                continue
            if len(polys) > 1 and not (side[poly[0]] < 0 and side[poly[-1]] < 0):
                n_slits += 1  # one side of a slit: closed against its chord it stood out as a flap
                continue
            poly = poly[:-1] if poly[0] == poly[-1] else poly
            if len(poly) < 3:
                continue
            lab = int(np.max(side[poly]))
            k = len(poly)
            inner, local_f = cap_patch(wv2[poly], cfg.cap_rings)  # (m, 3) ring vertices + centre
            m = len(inner)
            new_w = np.arange(n_w, n_w + m)
            n_w += m
            cap_w.append(inner)
            cap_lab.append(np.full(m, lab, np.int64))
            rim_src = src[any_unwelded[poly]]
            # ring vertices copy the rim vertex they lie inward of (their colour), the centre the first
            cap_src.append(np.concatenate([rim_src, np.tile(rim_src, (m - 1) // k), rim_src[:1]]))
            cap_v.append(np.concatenate([np.asarray(poly), new_w]))
            cap_f.append(local_f + n_v)
            n_v += k + m
    n_cap_faces = int(sum(len(c) for c in cap_f))
    if cap_f:
        src = np.concatenate([src] + cap_src)
        welded2 = np.concatenate([welded2] + cap_v)
        wv2 = np.concatenate([wv2] + cap_w)
        wl2 = np.concatenate([wl2] + cap_lab)
        new_f = np.concatenate([new_f] + cap_f)
    cap = np.full(len(src), -1, np.int64)
    if cap_src:
        cap[len(src) - sum(len(c) for c in cap_src):] = np.repeat(np.arange(len(cap_src)), [len(c) for c in cap_src])
    stats = {"cut_edges": int(cut_edge.sum()), "split_vertices": int(split.sum()), "caps": len(cap_f),
             "open_slit_sides": n_slits,
             **line,
             "cap_faces": n_cap_faces, "arm_faces": [int((fl == g).sum()) for g in range(1, n_labels)]}
    return Cut(vertices=wv2[welded2], faces=new_f, source=src, cap=cap, welded=welded2,
               welded_vertices=wv2, welded_labels=wl2, stats=stats)




def straighten_cut(wv: np.ndarray, wf: np.ndarray, cut_pairs: np.ndarray, split: np.ndarray,
                   rounds: int = 10, step: float = 0.5) -> tuple[np.ndarray, dict]:
    """Welded vertices (U, 3) with the cut line's inner vertices slid along the surface toward
    a smooth line: -> (vertices, {"cut_line_moved_mm": largest move (mm of the frame),
    "cut_line_length_ratio": the line's length after / before}).

    The cut runs along mesh edges between faces of two parts, so on a decimated mesh it is a
    saw-tooth one triangle deep, and once the arm moves away the teeth show as spikes on both
    rims. A few rounds of Laplacian smoothing along the line (each vertex halfway toward the
    mean of its two neighbours on the line; ends and junctions fixed), each followed by a
    projection back onto the input surface, take the teeth out; every vertex stays on the
    reconstructed surface."""
    import scipy.sparse as sp
    import trimesh

    U = len(wv)
    pairs = np.asarray(cut_pairs, np.int64)
    G = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(U, U)).tocsr()
    G = ((G + G.T) > 0).astype(np.float64)
    deg = np.asarray(G.sum(1)).ravel()
    mov = np.flatnonzero((deg == 2) & split)
    if not len(mov):
        return wv, {"cut_line_moved_mm": 0.0, "cut_line_length_ratio": 1.0}
    # candidates for the projection: the faces touching each moving vertex's 1-ring, so that
    # trimesh's vectorised point-triangle distance runs on a few pairs per vertex instead of a
    # closest_point query against the whole mesh (each result is on a face of the input, so on
    # its surface; a vertex that slides further than its 1-ring lands on the nearest of these)
    faces = np.asarray(wf, np.int64)
    F = len(faces)
    VF = sp.coo_matrix((np.ones(3 * F), (faces.ravel(), np.repeat(np.arange(F), 3))), shape=(U, F)).tocsr()
    ring = sp.coo_matrix((np.ones(3 * F), (np.repeat(np.arange(F), 3), faces.ravel())), shape=(F, U)).tocsr()
    near = (VF[mov] @ ring @ VF).tocsr()  # (M, F): faces touching the 1-ring of each moving vertex
    rows = np.repeat(np.arange(len(mov)), np.diff(near.indptr))
    cand = near.indices  # (pairs,) face index per (moving vertex, candidate)
    p = np.array(wv, np.float64, copy=True)
    tri = np.asarray(wv, np.float64)[faces[cand]]  # (pairs, 3, 3): the input surface
    Gm = G[mov]
    for _ in range(rounds):
        target = np.asarray(Gm @ p) / 2.0
        q = p[mov] + step * (target - p[mov])
        cp = trimesh.triangles.closest_point(tri, q[rows])  # (pairs, 3)
        d = np.linalg.norm(cp - q[rows], axis=1)
        best = np.full(len(mov), np.inf)
        np.minimum.at(best, rows, d)
        pick = np.flatnonzero(d == best[rows])
        p[mov[rows[pick]]] = cp[pick]
    length = lambda x: float(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1).sum())  # noqa: E731
    return p, {"cut_line_moved_mm": round(float(np.linalg.norm(p[mov] - wv[mov], axis=1).max() * 1000.0), 2),
               "cut_line_length_ratio": round(length(p) / max(length(np.asarray(wv, np.float64)), 1e-12), 4)}


def cap_patch(rim: np.ndarray, rings: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A smooth patch closing a rim (k, 3) (the order its faces run): -> (new vertices (m, 3):
    ``R - 1`` inner rings of k, then the centre; faces (F, 3) indexing [rim, new vertices]).

    R = min(rings, k // 6) rings of quads shrink the rim toward its centre, and the new vertices
    are placed where the uniform Laplacian vanishes with the rim fixed (a membrane): a plain fan
    from the centre leaves slivers and a star of normals that shows once the arm moves away."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    rim = np.asarray(rim, np.float64)
    k = len(rim)
    R = int(max(1, min(rings, k // 6)))
    i = np.arange(k)
    j = np.roll(i, -1)
    faces = []
    for r in range(R - 1):  # quad strip between ring r (outer) and r + 1
        o, n = r * k, (r + 1) * k
        faces += [np.stack([o + j, o + i, n + i], 1), np.stack([o + j, n + i, n + j], 1)]
    c = R * k
    faces.append(np.stack([(R - 1) * k + j, (R - 1) * k + i, np.full(k, c)], 1))
    faces = np.concatenate(faces).astype(np.int64)
    # membrane: L x = 0 on the new vertices, the rim fixed
    N = c + 1
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(N, N)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    L = sp.diags(np.asarray(A.sum(1)).ravel()) - A
    free = np.arange(k, N)
    L_ff = L[free][:, free].tocsc()
    rhs = -(L[free][:, :k] @ rim)
    inner = np.stack([np.atleast_1d(spla.spsolve(L_ff, rhs[:, d])) for d in range(3)], 1)
    return inner.reshape(-1, 3), faces


def part_bones(names: list[str], parents) -> list[np.ndarray]:
    """Bone indices of each part: [the rest, ARM_ROOTS[0]'s subtree, ...]."""
    J = len(names)
    subs = []
    for root in ARM_ROOTS:
        sub = {names.index(root)}
        grew = True
        while grew:
            grew = False
            for j, p in enumerate(parents):
                if p in sub and j not in sub:
                    sub.add(j)
                    grew = True
        subs.append(np.array(sorted(sub)))
    rest = np.setdiff1d(np.arange(J), np.concatenate(subs))
    return [rest] + subs


def part_seams(body_vertices: np.ndarray, body_faces: np.ndarray, body_labels: np.ndarray) -> list[np.ndarray]:
    """Per arm part, the body's points (n, 3) on its seam with the other parts: vertices of
    that part with a neighbour of another (the ring around the shoulder)."""
    f = np.asarray(body_faces)
    lab = np.asarray(body_labels)
    out = []
    for g in range(1, len(ARM_ROOTS) + 1):
        lf = lab[f] == g
        mixed = lf.any(1) & ~lf.all(1)
        ids = np.unique(f[mixed][lf[mixed]])
        out.append(np.asarray(body_vertices)[ids])
    return out


def separate_weights(weights: np.ndarray, vertices: np.ndarray, labels: np.ndarray, parts: list[np.ndarray],
                     seams: list[np.ndarray], scale: float = 1.0, cfg: CutConfig = CutConfig()) -> np.ndarray:
    """Dense weights (U, J) of a cut surface's welded vertices (U, 3) with part ``labels`` (U,):
    beyond ``keep_radius`` (+ ``rigid_ramp``) of the body's arm seams (``part_seams``) a vertex
    keeps only its own part's bones (rows renormalised). Near the seams nothing changes."""
    from scipy.spatial import cKDTree

    W = np.array(weights, np.float32, copy=True)
    d_sh = np.stack([cKDTree(r).query(vertices, k=1)[0] if len(r) else np.full(len(vertices), np.inf)
                     for r in seams], 1)  # (U, arms)
    for g, bones in enumerate(parts):
        sel = np.flatnonzero(labels == g)
        if not len(sel):
            continue
        d = d_sh[sel, g - 1] if g > 0 else d_sh[sel].min(1)
        t = np.clip((d - cfg.keep_radius * scale) / max(cfg.rigid_ramp * scale, 1e-9), 0, 1).astype(np.float32)
        other = np.ones(W.shape[1], bool)
        other[bones] = False
        Ws = W[sel]
        own = Ws[:, ~other].sum(1)
        fade = np.where(own > 1e-3, t, 0)  # a vertex with nothing of its own part keeps its weights
        Ws[:, other] *= (1 - fade)[:, None]
        W[sel] = Ws / np.maximum(Ws.sum(1, keepdims=True), 1e-12)
    return W
