"""The Anny body in phorhum's camera: model wrapper, ``phorhum-body/1`` records, the fitter.

One API for everything that needs a body::

    from phorhum_cli.body import get_body, fit_photo, save_fit, BodyParams, body_of_example

Heavy imports (torch, anny, mediapipe) happen in the submodules, when they are used.
"""
from __future__ import annotations

from .params import BODY_FORMAT, BodyParams, body_of_example, read_body

__all__ = ["BODY_FORMAT", "BodyParams", "body_of_example", "read_body", "get_body", "fit_body", "fit_photo",
           "fit_crop", "save_fit", "FitConfig"]


def __getattr__(name: str):
    if name == "get_body":
        from .model import get_body
        return get_body
    if name in ("fit_body", "FitConfig"):
        from . import fit
        return getattr(fit, name)
    if name in ("fit_photo", "fit_crop", "save_fit"):
        from . import photo
        return getattr(photo, name)
    raise AttributeError(name)
