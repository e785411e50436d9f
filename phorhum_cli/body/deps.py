"""Imports of Anny and roma without the 1.7 s of ``torch._dynamo`` (and 0.7 s of sympy) they
would otherwise cost.

roma (which Anny needs at >= 1.7.1) wraps two autograd Functions at import time with
``torch._dynamo.disable``; touching ``torch._dynamo`` imports Dynamo (1.6-1.8 s on this 2-core
machine, measured as ``python -c "import torch, roma"`` minus ``import torch``), the biggest
single import of a ``phorhum fit`` or ``reconstruct`` after torch itself. Those wrapped functions
only run under ``torch.compile``, which phorhum never uses. So for the duration of the first import
``torch._dynamo`` is a stand-in whose ``disable`` defers the real one to the wrapped function's
first call (what ``torch._compile._disable_dynamo`` does inside torch, which is private API), and
whose every other attribute imports the real Dynamo. Afterwards the stand-in is removed and
``torch._dynamo`` is torch's lazy module again.

Anny's kinematics also get roma's rigid transforms built without roma (:func:`rigid_homogeneous`
says why: sympy).
"""
from __future__ import annotations

import contextlib
import functools
import sys
import types
from typing import Any, Callable, Iterator


def _deferred_disable(fn: Callable | None = None, recursive: bool = True, **kwargs: Any) -> Any:
    """``torch._dynamo.disable(fn)``, built on ``fn``'s first call instead of now."""
    if fn is None:  # decorator-factory use: @disable(recursive=False)
        return functools.partial(_deferred_disable, recursive=recursive, **kwargs)
    real: list[Callable] = []

    @functools.wraps(fn)
    def inner(*args: Any, **kw: Any) -> Any:
        if not real:
            import torch._dynamo

            real.append(torch._dynamo.disable(fn, recursive, **kwargs))
        return real[0](*args, **kw)

    return inner


class _DynamoStandIn(types.ModuleType):
    """Stands in for ``torch._dynamo`` while roma imports; anything but ``disable`` is the real one."""

    disable = staticmethod(_deferred_disable)

    def __getattr__(self, name: str) -> Any:
        import importlib

        return getattr(importlib.import_module("torch._dynamo"), name)


@contextlib.contextmanager
def deferred_dynamo() -> Iterator[None]:
    """While inside, ``torch._dynamo.disable`` is deferred (see the module docstring)."""
    import torch

    if "torch._dynamo" in sys.modules or "_dynamo" in vars(torch):
        yield  # already imported (or a stand-in already active): nothing to save
        return
    stand_in = _DynamoStandIn("torch._dynamo")
    setattr(torch, "_dynamo", stand_in)
    try:
        yield
    finally:
        if vars(torch).get("_dynamo") is stand_in:
            delattr(torch, "_dynamo")


def import_roma() -> types.ModuleType:
    """``import roma``, without importing ``torch._dynamo``."""
    if "roma" in sys.modules:
        return sys.modules["roma"]
    with deferred_dynamo():
        import roma
    return roma


def import_anny() -> types.ModuleType:
    """``import anny`` (which imports roma), without importing ``torch._dynamo``; Anny's forward
    kinematics then build their rigid transforms with :func:`rigid_homogeneous`."""
    if "anny" in sys.modules:
        return sys.modules["anny"]
    with deferred_dynamo():
        import anny
        import anny.utils.kinematics as kinematics
    original = getattr(kinematics, "_rigid", None)
    if original is not None and not getattr(original, "_phorhum", False):
        def _rigid(rotation, translation):  # Anny's own, without roma's shape broadcasting
            if rotation.shape[:-2] != translation.shape[:-1]:
                return original(rotation, translation)
            return rigid_homogeneous(rotation, translation)

        _rigid._phorhum = True
        kinematics._rigid = _rigid
    return anny


def rigid_homogeneous(rotation, translation):
    """``roma.Rigid(rotation, translation).to_homogeneous()`` for equal batch shapes, the same
    concatenation without roma: rotation (..., 3, 3), translation (..., 3) -> (..., 4, 4).

    Why not roma: its constructor calls ``torch.broadcast_shapes``, whose first call imports
    torch's symbolic shapes and sympy (0.7 s of every process that poses a body: Anny's forward
    kinematics build every bone transform this way)."""
    import torch

    top = torch.cat((rotation, translation[..., None]), dim=-1)
    bottom = torch.zeros(top.shape[:-2] + (1, 4), dtype=top.dtype, device=top.device)
    bottom[..., 3] = 1.0
    return torch.cat((top, bottom), dim=-2)
