"""A dark person brightened for MediaPipe: its landmark and segmentation models miss the legs of
a person in dark clothes in a dark photo (or find nobody at all in an underexposed one), and find
them in the same picture through a gamma curve.

Used by ``detect.people`` (the person in the photo) and ``body.landmarks`` (the landmarks the body
is fitted to); only the models see the brightened pixels, never the reconstruction.
"""
from __future__ import annotations

import numpy as np

DARK_PERSON = 0.25
"""Median luminance of the person (MediaPipe's matte > 0.5) below which MediaPipe runs again on the
brightened picture."""
DARK_TARGET = 0.45
"""The median luminance a dark person is brightened to."""

_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def person_luminance(image_rgb: np.ndarray, mask: np.ndarray | None, samples: int = 512) -> float:
    """Median luminance in [0, 1] of the person in ``image_rgb`` (H, W, 3) uint8: where ``mask``
    (any size, resized to the image) is above 0.5; the whole picture where the mask is missing or
    covers fewer than 100 pixels. A picture larger than ``samples`` on its longest side is read
    at every k-th pixel (its mask too, where it has the picture's size), ~``samples``² of them."""
    step = max(1, max(image_rgb.shape[:2]) // samples)
    if step > 1:
        if mask is not None and np.shape(mask) == image_rgb.shape[:2]:
            mask = np.asarray(mask)[::step, ::step]
        image_rgb = image_rgb[::step, ::step]
    lum = (image_rgb.reshape(-1, 3).astype(np.float32) @ _LUMA).reshape(image_rgb.shape[:2]) / 255.0
    if mask is not None:
        import cv2

        m = np.asarray(mask, np.float32)
        if m.shape != lum.shape:
            m = cv2.resize(m, lum.shape[::-1], interpolation=cv2.INTER_LINEAR)
        m = m > 0.5
        if int(m.sum()) >= 100:
            return float(np.median(lum[m]))
    return float(np.median(lum))


def brightened(image_rgb: np.ndarray, luminance: float, target: float = DARK_TARGET) -> np.ndarray:
    """``image_rgb`` (H, W, 3) uint8 through the gamma curve that takes ``luminance`` to
    ``target``; the exponent is clipped to [0.25, 1], so it only brightens (a bright picture comes
    back unchanged)."""
    g = float(np.clip(np.log(target) / np.log(min(max(luminance, 1e-3), 0.999)), 0.25, 1.0))
    lut = np.round(255.0 * (np.arange(256) / 255.0) ** g).astype(np.uint8)
    return lut[image_rgb]
