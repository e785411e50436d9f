"""The weights shipped in the package reconstruct a held-out generated person."""
import pytest

from phorhum_cli.io.checkpoints import BODY_FREE_WEIGHTS, BODY_WEIGHTS, DEFAULT_WEIGHTS

pytestmark = pytest.mark.slow

# Chosen from `phorhum evaluate` on the held-out test split (README): on this subject the shipped
# body-prior weights (small-body-c step 500) score Ch 0.79 / IoU 0.75 / NC 0.87 with the body
# fitted to its picture (small-body-a 2,300 before them: 0.95 / 0.72 / 0.85), the body-free
# weights Ch 2.44 / IoU 0.65 / NC 0.80,
# and the untrained `small` model (its ellipsoid prior alone) 0.42 / 0.73, see the last test.
IOU_MIN = 0.56
NC_MIN = 0.75


def test_shipped_weights_load_and_reconstruct_a_heldout_subject():
    from pathlib import Path

    from phorhum_cli.eval.runner import EvalSettings, evaluate_example, load_example
    from phorhum_cli.io.checkpoints import load_model

    assert DEFAULT_WEIGHTS.exists(), "the package must ship trained weights"
    assert DEFAULT_WEIGHTS.stat().st_size < 50e6
    model = load_model(None)
    ex = load_example(Path(__file__).parent / "data" / "heldout_test_ex000000.npz")
    settings = EvalSettings(resolution=128, n_points=20_000, n_p2s=5_000, n_volume=50_000)
    row, _ = evaluate_example(model, ex, settings)
    assert row["iou"] >= IOU_MIN, row
    assert row["nc"] >= NC_MIN, row
    assert 0.7 < row["icp_scale"] < 1.4, row


def test_untrained_small_model_fails_the_same_check():
    """The threshold above means something: the `small` preset with its initial weights (the
    ellipsoid prior plus a random MLP) stays below it on the same subject."""
    from pathlib import Path

    import torch

    from phorhum_cli.config import ModelConfig
    from phorhum_cli.eval.runner import EvalSettings, evaluate_example, load_example
    from phorhum_cli.model.phorhum import build_model

    torch.manual_seed(0)
    model = build_model(ModelConfig.small()).eval()
    ex = load_example(Path(__file__).parent / "data" / "heldout_test_ex000000.npz")
    settings = EvalSettings(resolution=128, n_points=20_000, n_p2s=5_000, n_volume=50_000)
    row, _ = evaluate_example(model, ex, settings)
    assert row["iou"] < IOU_MIN and row["nc"] < NC_MIN, row


def test_shipped_body_model_beats_the_previous_weights():
    """The default (body-prior) weights reconstruct the held-out subject better than the
    body-free weights shipped before them: lower Chamfer, higher IoU and NC (this can fail)."""
    from pathlib import Path

    from phorhum_cli.eval.runner import EvalSettings, evaluate_example, load_example
    from phorhum_cli.io.checkpoints import load_model

    assert DEFAULT_WEIGHTS == BODY_WEIGHTS and BODY_FREE_WEIGHTS.exists()
    ex = load_example(Path(__file__).parent / "data" / "heldout_test_ex000000.npz")
    settings = EvalSettings(resolution=128, n_points=20_000, n_p2s=5_000, n_volume=50_000)
    new, _ = evaluate_example(load_model(BODY_WEIGHTS), ex, settings)
    old, _ = evaluate_example(load_model(BODY_FREE_WEIGHTS), ex, settings)
    assert new["body_fallback"] == 0  # the body was fitted, not skipped
    assert new["ch"] < old["ch"] and new["iou"] > old["iou"] and new["nc"] > old["nc"], (new, old)


def leg_ends(mesh_path) -> tuple[float, float]:
    """Height (m) of the lowest vertex of the left and the right leg of an upright result mesh
    (Y-up, standing on y = 0, x = 0 between the feet), on its largest connected piece: a foot
    that came out as a separate blob under a leg that ends above it is not attached."""
    import trimesh

    pieces = trimesh.load(mesh_path, force="mesh").split(only_watertight=False)
    v = max(pieces, key=lambda m: len(m.faces)).vertices
    low = v[:, 1] < 0.5
    return float(v[low & (v[:, 0] < -0.05), 1].min()), float(v[low & (v[:, 0] > 0.05), 1].min())


def test_shipped_weights_keep_both_feet_of_the_real_photo(tmp_path):
    """On the real photo examples/pifu_ryota.png both legs of the mesh's largest piece reach the
    floor (lowest vertex of each within 5 cm of it). small-body-c (step 1,700: better on the
    generated test split) ended the left leg 18 cm above the floor; its step 500, shipped for a
    day, left the left foot as a separate piece under a leg ending 18 cm up (the test then looked
    at all pieces and passed it); small-body-d 400 kept it attached, and small-body-g 500 bounds
    how far the network may carve into the fitted body (2.5 cm) so that every one of its
    checkpoints kept both legs, as did small-body-i's, small-body-i2's and small-body-k's (the mean of k's
    checkpoints 400-550, and its soup with small-body-y shipped now; this can fail). Also: no blades behind the hands."""
    from pathlib import Path

    from phorhum_cli.pipeline import reconstruct

    photo = Path(__file__).resolve().parents[1] / "examples" / "pifu_ryota.png"
    rec = reconstruct(photo, tmp_path, resolution=128)
    left, right = leg_ends(Path(rec["out_dir"]) / "mesh_albedo.glb")
    assert left < 0.05 and right < 0.05, (left, right)
    # the same reconstruction, seen from the side: the sleeves' blades behind the hands
    # (ModelConfig.body_residual_arms_back, 0.06 m in the shipped config): 4-7 cm behind the
    # fitted hands and forearms, against 13-20 cm with the same weights without the bound
    behind = depth_behind_arms(Path(rec["out_dir"]))
    assert len(behind) >= 4 and max(behind) < 0.10, behind


def depth_behind_arms(out_dir) -> list[float]:
    """How far (m) the mesh reaches behind the fitted arms of a result, at the heights of the hands
    and forearms (49-55 % of the mesh's height): per height and side, the section's loop around
    the fitted arm against that arm's own loop (upright frame, +z toward the camera)."""
    import json

    import numpy as np
    import trimesh

    s = np.load(out_dir / "surface.npz")
    offset = np.asarray(json.loads((out_dir / "result.json").read_text())["upright_offset"])
    mesh = trimesh.Trimesh(s["vertices"] * np.array([1.0, -1.0, -1.0]) + offset, s["faces"], process=False)
    body = trimesh.load(out_dir / "body.glb", force="mesh")
    out = []
    for frac in (0.49, 0.52, 0.55):
        y = frac * mesh.bounds[1, 1]
        cut_b = body.section(plane_origin=[0, y, 0], plane_normal=[0, 1, 0])
        cut_m = mesh.section(plane_origin=[0, y, 0], plane_normal=[0, 1, 0])
        if cut_b is None or cut_m is None:
            continue
        for side in (1.0, -1.0):
            arms = [e for e in cut_b.discrete if side * e[:, 0].mean() > 0.17]
            loops = [e for e in cut_m.discrete if side * e[:, 0].mean() > 0.12]
            if arms and loops:
                arm = max(arms, key=len)
                c = arm.mean(0)
                loop = min(loops, key=lambda e: float(np.abs(e.mean(0) - c)[[0, 2]].sum()))
                out.append(float(arm[:, 2].min() - loop[:, 2].min()))
    return out
