"""A reconstruction folder as pipeline.reconstruct writes it, from a tiny random network."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import trimesh

from phorhum_cli import camera


def make_result_dir(root: Path, sub: int = 3) -> Path:
    """A reconstruction folder like pipeline.reconstruct writes, from a tiny random network."""
    import torch

    from phorhum_cli.config import ModelConfig
    from phorhum_cli.io.checkpoints import save_model
    from phorhum_cli.io.images import save_png
    from phorhum_cli.model.phorhum import build_model

    torch.manual_seed(0)
    model = build_model(ModelConfig.tiny()).eval()
    ck = root / "tiny.safetensors"
    save_model(model, ck)
    d = root / "subject"
    d.mkdir()
    rng = np.random.default_rng(0)
    img = (rng.random((32, 32, 3)) * 255).astype(np.uint8)
    save_png(d / "input.png", img)
    m = trimesh.creation.icosphere(subdivisions=sub, radius=0.35)
    m.vertices = m.vertices * np.array([0.8, 2.0, 0.6]) + np.array(camera.BOX_CENTER)
    v = m.vertices.astype(np.float32)
    x = torch.from_numpy(img).float().div(255).permute(2, 0, 1)[None]
    with torch.no_grad():
        enc = model.encode(x)
        _, alb = model.query(enc, torch.from_numpy(v)[None])
        n = torch.from_numpy(m.vertex_normals.astype(np.float32))[None]
        shading = model.shade(n, enc.code)
    alb, shading, code = alb[0].numpy(), shading[0].numpy(), enc.code[0].numpy()
    np.savez(d / "surface.npz", vertices=v, faces=m.faces.astype(np.int32), albedo=alb,
             normals=m.vertex_normals.astype(np.float32), shading=shading, code=code)
    (d / "light.json").write_text(json.dumps({"format": "phorhum-light/1", "code": code.tolist(), "sh9": None}))
    from phorhum_cli.io.meshes import camera_to_upright, write_mesh
    up, off = camera_to_upright(v)
    write_mesh(d / "mesh_albedo.glb", up, m.faces, alb)
    write_mesh(d / "mesh_shaded.glb", up, m.faces, np.clip(alb * shading, 0, 1))
    (d / "result.json").write_text(json.dumps({
        "format": "phorhum-result/1", "image": "generated", "checkpoint": str(ck), "resolution": 32,
        "files": {"input": "input.png", "mesh_albedo": "mesh_albedo.glb", "mesh_shaded": "mesh_shaded.glb",
                  "surface": "surface.npz", "light": "light.json"},
        "crop": None, "upright_offset": [float(o) for o in off]}))
    return d
