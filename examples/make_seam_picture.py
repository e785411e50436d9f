"""The seams under the arms, as a viewer shows them: the mid-body of each reconstruction from the
front, the side and the back, faces shaded by the mesh's own normals (the meshes carry none, so
every viewer computes them from the faces), one row per result folder (README, "The network").

Run: .venv/bin/python examples/make_seam_picture.py OUT.png RESULT_DIR...

It also prints, per mesh, the share of face pairs that meet at more than 60 degrees (the teeth
of a seam) and of vertices whose normal leaves its neighbours' mean by more than 0.1 (1 - cos).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def sharpness(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, float]:
    """(share of adjacent face pairs at > 60 degrees, share of vertices with 1 - cos > 0.1 against
    their neighbours' mean normal)."""
    import scipy.sparse as sp
    import trimesh

    from phorhum_cli.synth.garments import vertex_normals

    m = trimesh.Trimesh(vertices, faces, process=False)
    sharp = float((m.face_adjacency_angles > np.radians(60)).mean())
    n = vertex_normals(vertices, faces)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(vertices),) * 2).tocsr()
    mean = (a + a.T) @ n
    mean /= np.linalg.norm(mean, axis=1, keepdims=True) + 1e-9
    rough = float((1.0 - (n * mean).sum(1) > 0.1).mean())
    return sharp, rough


def main() -> None:
    from PIL import Image

    from phorhum_cli.light.code import rotate_about_vertical
    from phorhum_cli.render.mesh_render import normals_to_rgb, render_mesh
    from phorhum_cli.synth.garments import vertex_normals

    out, dirs = Path(sys.argv[1]), [Path(d) for d in sys.argv[2:]]
    rows = []
    for d in dirs:
        s = np.load(d / "surface.npz")
        v0, f = s["vertices"].astype(np.float64), s["faces"]
        sharp, rough = sharpness(v0, f)
        print(f"{d}: {len(v0)} vertices, face pairs > 60 deg {100 * sharp:.3f} %, rough vertices {100 * rough:.2f} %")
        c = 0.5 * (v0.min(0) + v0.max(0))
        tiles = []
        for ang in (0.0, 90.0, 180.0):
            v = rotate_about_vertical(v0, ang, c)
            img, mask = render_mesh(v, f, normals_to_rgb(vertex_normals(v, f)), 800, 800)
            img[~mask] = 1.0
            tiles.append((img * 255).astype(np.uint8)[190:470, 200:600])
        rows.append(np.concatenate(tiles, 1))
    Image.fromarray(np.concatenate(rows, 0)).save(out)
    print(out)


if __name__ == "__main__":
    main()
