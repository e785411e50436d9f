import pytest
import torch

from phorhum_cli import camera
from phorhum_cli.config import ModelConfig
from phorhum_cli.errors import ConfigError
from phorhum_cli.model.fields import positional_encoding
from phorhum_cli.model.phorhum import build_model, count_parameters


def _points(b, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(b, n, 3, generator=g) - 0.5) * torch.tensor(camera.BOX_HALF) + torch.tensor(camera.BOX_CENTER)


def test_tiny_output_shapes():
    cfg = ModelConfig.tiny()
    m = build_model(cfg)
    enc = m.encode(torch.rand(2, 3, cfg.image_size, cfg.image_size))
    assert enc.features.shape[:2] == (2, cfg.feature_dim)
    assert enc.code.shape == (2, 16)
    sdf, alb = m.query(enc, _points(2, 7))
    assert sdf.shape == (2, 7) and alb.shape == (2, 7, 3)
    assert float(alb.min()) >= 0.0 and float(alb.max()) <= 1.0
    sdf2, alb2, grad = m.query_with_normals(enc, _points(2, 7))
    assert grad.shape == (2, 7, 3)
    s = m.shade(grad, enc.code)
    assert s.shape == (2, 7, 3) and float(s.min()) >= 0.0
    assert m.sharpness.requires_grad


def test_normals_equal_finite_differences():
    torch.manual_seed(1)
    cfg = ModelConfig.tiny()
    m = build_model(cfg).double()
    enc = m.encode(torch.rand(1, 3, cfg.image_size, cfg.image_size, dtype=torch.float64))
    p = _points(1, 5).double()
    _, _, grad = m.query_with_normals(enc, p)
    eps = 1e-5
    fd = torch.zeros_like(p)
    for a in range(3):
        d = torch.zeros(3, dtype=torch.float64)
        d[a] = eps
        fd[..., a] = (m.query_sdf(enc, p + d) - m.query_sdf(enc, p - d)) / (2 * eps)
    assert torch.allclose(grad, fd, atol=1e-6, rtol=1e-5)


def test_paper_parameter_count_within_15_percent():
    n = count_parameters(build_model(ModelConfig.paper()))
    assert abs(n - 48.8e6) / 48.8e6 < 0.15, n


def test_small_is_a_few_million():
    n = count_parameters(build_model(ModelConfig.small()))
    assert 1e6 < n < 10e6


def test_positional_encoding_size():
    x = torch.zeros(4, 3)
    assert positional_encoding(x, 6).shape == (4, 39)


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError):
        ModelConfig(image_size=100)
    with pytest.raises(ConfigError):
        ModelConfig.preset("huge")
    with pytest.raises(ConfigError):
        ModelConfig.from_json("{not json")


# ------------------------------------------------------------------ feature interpolation
def _texel_pair_jump(mode: str, u_offset: float) -> float:
    """|grad d(p + h/2 x) - grad d(p - h/2 x)| for h = 1e-4 m around a point whose projection
    lies u_offset texels right of a feature texel centre (where bilinear's pieces meet)."""
    from phorhum_cli.model.phorhum import with_feature_interp

    torch.manual_seed(0)
    cfg = ModelConfig.tiny()
    m = build_model(cfg).double()
    # The geometric init makes the MLP's output tiny; scale it so the features matter.
    torch.nn.init.normal_(m.field.out.weight, 0.0, 0.3)
    with_feature_interp(m, mode)
    enc = m.encode(torch.rand(1, 3, cfg.image_size, cfg.image_size, dtype=torch.float64))
    W = enc.features.shape[-1]  # 16 texels of 0.14 m at the subject distance
    u = (2 * 8 + 1) / W - 1 + 2 * u_offset / W
    v = (2 * 5 + 1) / W - 1 + 0.6 / W
    z = camera.SUBJECT_DISTANCE
    p = torch.tensor([[[u * z / camera.FOCAL, v * z / camera.FOCAL, z]]], dtype=torch.float64)
    dx = torch.tensor([0.5e-4, 0.0, 0.0], dtype=torch.float64)
    g = [m.query_with_normals(enc, p + s * dx)[2] for s in (-1, 1)]
    return float((g[1] - g[0]).norm())


def test_cubic_normals_are_continuous_across_a_feature_texel_edge():
    jump = {mode: (_texel_pair_jump(mode, 0.0), _texel_pair_jump(mode, 0.5))
            for mode in ("bilinear", "bicubic", "bspline")}
    # Measured (edge, inside a texel): bilinear 4.5e-3 / 2.5e-4 (inside: the field's curvature
    # over 0.1 mm); bicubic 2.9e-4 / 2.6e-4 and bspline 3.0e-4 / 2.5e-4: no jump.
    edge, inside = jump["bilinear"]
    assert edge > 3e-3 and edge > 10 * inside
    for mode in ("bicubic", "bspline"):
        edge, inside = jump[mode]
        assert edge < 4e-4 and edge < 1.5 * inside, (mode, jump[mode])
    assert all(inside < 4e-4 for _, inside in jump.values())


def test_feature_interp_field_presets_and_validation():
    from phorhum_cli.model.phorhum import with_feature_interp

    assert ModelConfig.paper().feature_interp == "bilinear"  # the paper's b
    assert ModelConfig.tiny().feature_interp == "bilinear"
    assert ModelConfig.small().feature_interp == "bspline"
    with pytest.raises(ConfigError, match="feature_interp"):
        ModelConfig(feature_interp="nearest")
    m = build_model(ModelConfig.tiny())
    assert with_feature_interp(m, "bilinear").cfg.feature_interp == "bilinear"
    with pytest.raises(ConfigError):
        with_feature_interp(m, "cubic")
    # the same parameters read every way: bicubic equals bilinear on texel centres
    enc = m.encode(torch.rand(1, 3, 32, 32))
    W = enc.features.shape[-1]
    uv = (2 * torch.arange(3, 6, dtype=torch.float32) + 1) / W - 1
    z = camera.SUBJECT_DISTANCE
    p = torch.stack([uv * z / camera.FOCAL, uv * z / camera.FOCAL, torch.full_like(uv, z)], -1)[None]  # (1, 3, 3)
    a = with_feature_interp(m, "bilinear").sample_features(enc, p)
    b = with_feature_interp(m, "bicubic").sample_features(enc, p)
    assert torch.allclose(a, b, atol=1e-5)


def _old_checkpoint(tmp_path, cfg: ModelConfig):
    """A checkpoint as written before ModelConfig had feature_interp."""
    import dataclasses
    import json

    from phorhum_cli.io.checkpoints import FORMAT, atomic_save_tensors

    model = build_model(cfg)
    raw = dataclasses.asdict(cfg)
    del raw["feature_interp"]
    path = tmp_path / f"old-{cfg.name}.safetensors"
    atomic_save_tensors(model.state_dict(), path, {"format": FORMAT, "model_config": json.dumps(raw)})
    return path, model


@pytest.mark.parametrize("name, expected", [("tiny", "bilinear"), ("small", "bspline"),
                                            ("paper", "bilinear"), ("mine", "bilinear")])
def test_old_config_checkpoints_load_with_their_presets_interpolation(tmp_path, name, expected):
    import dataclasses

    from phorhum_cli.io.checkpoints import load_model

    path, model = _old_checkpoint(tmp_path, dataclasses.replace(ModelConfig.tiny(), name=name))
    loaded = load_model(path)
    assert loaded.cfg.feature_interp == expected
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v)


def test_new_checkpoints_keep_their_interpolation(tmp_path):
    import dataclasses

    from phorhum_cli.io.checkpoints import load_model, save_model

    cfg = dataclasses.replace(ModelConfig.tiny(), feature_interp="bilinear")
    save_model(build_model(cfg), tmp_path / "new.safetensors")
    assert load_model(tmp_path / "new.safetensors").cfg == cfg


def test_shipped_weights_load_with_bspline_features():
    from phorhum_cli.io.checkpoints import BODY_FREE_WEIGHTS, load_model

    m = load_model(BODY_FREE_WEIGHTS)  # its stored config predates feature_interp
    assert m.cfg.name == "small" and m.cfg.feature_interp == "bspline"
    d = load_model(None)  # the default: the body-prior model, trained with B-spline reads
    assert d.cfg.name == "small-body" and d.cfg.prior == "body" and d.cfg.feature_interp == "bspline"
