"""A tiny dataset in the `phorhum synth` format, built from analytic spheres."""
import json

import numpy as np
import trimesh

from phorhum_cli import camera
from phorhum_cli.render.mesh_render import render_mesh


def make_dataset(root, n=2, size=32):
    root.mkdir(parents=True, exist_ok=True)
    (root / "dataset.json").write_text(json.dumps({"format": "phorhum-synth/1", "resolution": size, "count": n}))
    shard = root / "shard-0000"
    shard.mkdir(exist_ok=True)
    for i in range(n):
        m = trimesh.creation.icosphere(subdivisions=3, radius=0.4 + 0.1 * i)
        m.apply_translation(camera.BOX_CENTER)
        v = m.vertices.astype(np.float32)
        alb = np.tile(np.array([[200, 120, 60]], np.uint8), (len(v), 1))
        nrm = np.asarray(m.vertex_normals, np.float32)
        vals = np.concatenate([nrm, alb / 255.0, alb / 255.0 * 0.8], axis=1)
        img, mask = render_mesh(v, m.faces, vals, size, size)
        to8 = lambda x: (np.clip(x, 0, 1) * 255).astype(np.uint8)
        np.savez(shard / f"ex-{i:06d}.npz", image=to8(img[..., 6:9]), albedo_front=to8(img[..., 3:6]),
                 albedo_back=to8(img[..., 3:6]), normal_front=img[..., 0:3].astype(np.float16),
                 mask=mask.astype(np.uint8), sh9=np.zeros((9, 3), np.float32), mesh_vertices=v,
                 mesh_faces=m.faces.astype(np.int32), mesh_albedo=alb,
                 meta=np.array(json.dumps({"index": i})))
    return root
