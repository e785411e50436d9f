"""Feature-map reads of phorhum_cli.model.sampling against direct formulas."""
import pytest
import torch
import torch.nn.functional as F

from phorhum_cli.model.sampling import sample_map


def _bspline_16_taps(f: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """The uniform cubic B-spline written out: 4 x 4 texels with clamped indices."""
    B, C, h, w = f.shape
    x = ((uv[..., 0] + 1) * w - 1) / 2
    y = ((uv[..., 1] + 1) * h - 1) / 2

    def basis(t):
        return torch.stack([(1 - t) ** 3 / 6, (3 * t ** 3 - 6 * t ** 2 + 4) / 6,
                            (-3 * t ** 3 + 3 * t ** 2 + 3 * t + 1) / 6, t ** 3 / 6], -1)

    ix, iy = torch.floor(x).long(), torch.floor(y).long()
    wx, wy = basis(x - ix), basis(y - iy)
    out = torch.zeros(B, uv.shape[1], C, dtype=f.dtype)
    for a in range(4):
        for c in range(4):
            yy, xx = (iy - 1 + a).clamp(0, h - 1), (ix - 1 + c).clamp(0, w - 1)
            for b in range(B):
                out[b] += (wy[b, :, a] * wx[b, :, c])[:, None] * f[b][:, yy[b], xx[b]].T
    return out


def _texel_ndc(k: float, size: int) -> float:
    return (2 * k + 1) / size - 1


def test_bspline_equals_its_16_tap_definition_with_exact_gradient():
    torch.manual_seed(0)
    f = torch.randn(2, 5, 12, 10, dtype=torch.float64)
    uv = ((torch.rand(2, 50, 2, dtype=torch.float64) * 2 - 1) * 0.6).requires_grad_(True)
    got = sample_map(f, uv, "bspline")
    assert got.shape == (2, 50, 5)
    assert torch.allclose(got, _bspline_16_taps(f, uv.detach()), atol=1e-12)
    (g,) = torch.autograd.grad(got.sum(), uv)
    e = torch.zeros_like(uv)
    e[..., 1] = 1e-6
    fd = (_bspline_16_taps(f, uv.detach() + e) - _bspline_16_taps(f, uv.detach() - e)).sum(-1) / 2e-6
    assert torch.allclose(g[..., 1], fd, atol=1e-6)


def test_bspline_reproduces_linear_maps_and_blurs_texel_centres_1_4_1():
    h = w = 16
    yy, xx = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64),
                            indexing="ij")
    ramp = (3.0 * xx - 2.0 * yy + 1.0)[None, None]  # (1, 1, h, w)
    x, y = torch.tensor([4.3, 7.0, 9.75]), torch.tensor([5.5, 8.2, 6.0])
    uv = torch.stack([(2 * x + 1) / w - 1, (2 * y + 1) / h - 1], -1)[None].double()  # (1, 3, 2)
    # B-splines reproduce linear functions exactly (away from the clamped border)
    assert torch.allclose(sample_map(ramp, uv, "bspline")[0, :, 0], (3 * x - 2 * y + 1).double(), atol=1e-12)
    # a single bright texel is read at its centre as 4/6 x 4/6 of itself, 1/6 x 4/6 one texel away
    spike = torch.zeros(1, 1, h, w, dtype=torch.float64)
    spike[..., 8, 8] = 1.0
    at = torch.tensor([[[_texel_ndc(8, w), _texel_ndc(8, h)], [_texel_ndc(9, w), _texel_ndc(8, h)]]],
                      dtype=torch.float64)
    assert sample_map(spike, at, "bspline")[0, :, 0].tolist() == pytest.approx([16 / 36, 4 / 36])
    # bilinear and bicubic interpolate: the texel itself
    for mode in ("bilinear", "bicubic"):
        assert sample_map(spike, at, mode)[0, :, 0].tolist() == pytest.approx([1.0, 0.0], abs=1e-12)


def test_grid_sample_modes_are_torchs_and_bad_modes_raise():
    torch.manual_seed(1)
    f = torch.randn(1, 3, 8, 8)
    uv = torch.rand(1, 20, 2) * 2 - 1
    for mode in ("bilinear", "bicubic"):
        ref = F.grid_sample(f, uv[:, :, None], mode=mode, padding_mode="border", align_corners=False)
        assert torch.equal(sample_map(f, uv, mode), ref[..., 0].transpose(1, 2))
    with pytest.raises(ValueError, match="nearest"):
        sample_map(f, uv, "nearest")


def test_bspline_paths_agree_everywhere_and_training_path_has_a_double_backward():
    from phorhum_cli.model import sampling

    torch.manual_seed(2)
    f = torch.randn(2, 4, 9, 11, dtype=torch.float64)
    uv = (torch.rand(2, 200, 2, dtype=torch.float64) * 2 - 1) * 1.4  # beyond the border too
    ref = _bspline_16_taps(f, uv)
    assert torch.allclose(sampling._bspline_gather(f, uv), ref, atol=1e-12)
    assert torch.allclose(sampling._bspline_reads(f, uv), ref, atol=1e-12)
    # first derivatives agree (the normals of inference and of training are the same)
    u1, u2 = uv.clone().requires_grad_(True), uv.clone().requires_grad_(True)
    (g1,) = torch.autograd.grad(sampling._bspline_gather(f, u1).sum(), u1)
    (g2,) = torch.autograd.grad(sampling._bspline_reads(f, u2).sum(), u2)
    assert torch.allclose(g1, g2, atol=1e-10)
    # trainable features take the four reads: an eikonal-style loss on d/duv backpropagates
    ft = f.clone().requires_grad_(True)
    u = uv.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(sample_map(ft, u, "bspline").sum(), u, create_graph=True)
    (g ** 2).sum().backward()
    assert ft.grad is not None and float(ft.grad.abs().sum()) > 0
