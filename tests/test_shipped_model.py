"""The weights shipped in the package reconstruct a held-out generated person."""
import pytest

from phorhum_cli.io.checkpoints import DEFAULT_WEIGHTS

pytestmark = pytest.mark.slow

# Chosen from `phorhum evaluate` of the shipped model on the held-out test split (README):
# with these settings the shipped weights (step 5,000 of small-e) score IoU 0.65 / NC 0.80 on
# this subject, the previous shipped weights (step 1,800) 0.51 / 0.71, and the untrained `small`
# model (its ellipsoid prior alone) 0.42 / 0.73, see the last test.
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
