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
