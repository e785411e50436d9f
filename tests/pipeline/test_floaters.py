import numpy as np
import trimesh

from phorhum_cli.pipeline import drop_floaters


def test_small_detached_blobs_are_removed_large_parts_kept():
    big = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    tiny = trimesh.creation.icosphere(subdivisions=0, radius=0.02)  # 20 faces: 1.6 % of the big one
    tiny.apply_translation([1.0, 0, 0])
    half = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    half.apply_translation([-1.5, 0, 0])
    m = trimesh.util.concatenate([big, tiny, half])
    v, f = drop_floaters(np.asarray(m.vertices), np.asarray(m.faces))
    assert len(f) == len(big.faces) + len(half.faces)
    assert len(v) == len(big.vertices) + len(half.vertices)
    out = trimesh.Trimesh(v, f)
    assert abs(out.volume - (big.volume + half.volume)) < 1e-9


def test_components_off_the_body_are_removed():
    """With a fitted body, a sizeable blob 10 cm beside it goes; a shell 1 cm around it stays."""
    from phorhum_cli.body.field import BodySDF

    body = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    shell = trimesh.creation.icosphere(subdivisions=3, radius=0.31)  # "clothing" on the body
    blob = trimesh.creation.icosphere(subdivisions=3, radius=0.08)
    blob.apply_translation([0.5, 0, 0])  # 12 cm off the body's surface, as big in faces as the shell
    m = trimesh.util.concatenate([shell, blob])
    bsdf = BodySDF(body.vertices, body.faces, canonical=body.vertices)
    v, f = drop_floaters(np.asarray(m.vertices), np.asarray(m.faces), body=bsdf)
    assert len(f) == len(shell.faces)
    assert np.linalg.norm(v, axis=1).max() < 0.32
