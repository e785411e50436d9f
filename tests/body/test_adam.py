"""The fits' Adam is torch's, step for step (that it leaves torch._dynamo unimported:
tests/body/test_deps.py)."""
import torch

from phorhum_cli.body.adam import Adam


def _run(opt_cls, **kw):
    g = torch.Generator().manual_seed(0)
    a = torch.randn(7, 3, generator=g).requires_grad_(True)
    b = torch.randn(5, generator=g).requires_grad_(True)
    target = torch.randn(7, 3, generator=g)
    opt = opt_cls([a, b], **kw)
    for _ in range(60):
        opt.zero_grad()
        loss = ((a - target) ** 2).sum() + (b ** 4).sum() + (a.sum() * b.sum()).abs()
        loss.backward()
        opt.step()
    return a.detach(), b.detach(), float(loss)


def test_matches_torch_adam_bit_for_bit():
    for kw in ({"lr": 0.05}, {"lr": 0.01, "betas": (0.8, 0.99), "eps": 1e-6}):
        ours = _run(Adam, **kw)
        ref = _run(lambda ps, **k: torch.optim.Adam(ps, foreach=False, **k), **kw)
        assert torch.equal(ours[0], ref[0]) and torch.equal(ours[1], ref[1])
        assert ours[2] < 0.5 * _run(Adam, lr=0.0)[2]  # and it optimises: the loss at least halves
