"""Adam for the body fits (``fit_body``, the avatar's refit): a few tensors, ~100 steps.

Written here, not taken from ``torch.optim``, because constructing any ``torch.optim`` optimizer
imports ``torch._dynamo`` (``Optimizer.add_param_group`` is wrapped with torch's lazy
``_disable_dynamo``): 1.6-1.8 s of a 20 s ``reconstruct`` on this 2-core machine, for nothing
phorhum uses. The update is torch's single-tensor Adam (``foreach=False``, no weight decay, no
amsgrad) term for term; ``tests/body/test_adam.py`` checks it against ``torch.optim.Adam``.
"""
from __future__ import annotations

from typing import Sequence

import torch


class Adam:
    """Adam (Kingma & Ba) over ``params``; ``zero_grad()`` / ``step()`` like ``torch.optim.Adam``."""

    def __init__(self, params: Sequence[torch.Tensor], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8) -> None:
        self.params = list(params)
        self.lr, (self.beta1, self.beta2), self.eps = float(lr), betas, float(eps)
        self.t = 0
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        self.t += 1
        step = float(self.t)  # torch keeps the step as a float tensor: the same powers, bit for bit
        bc1 = 1.0 - self.beta1 ** step
        bc2_sqrt = (1.0 - self.beta2 ** step) ** 0.5
        for p, m, v in zip(self.params, self.m, self.v):
            if p.grad is None:
                continue
            g = p.grad
            m.lerp_(g, 1.0 - self.beta1)
            v.mul_(self.beta2).addcmul_(g, g, value=1.0 - self.beta2)
            denom = (v.sqrt() / bc2_sqrt).add_(self.eps)
            p.addcdiv_(m, denom, value=-self.lr / bc1)
