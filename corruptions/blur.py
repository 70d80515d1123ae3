"""Blur corruptions: defocus, glass, motion, zoom."""
from __future__ import annotations

import cv2
import numpy as np

from ._filters import gaussian
from ._filters import motion_blur as _motion_blur
from ._rng import integers
from .params import PARAMS, zoom_factors


def disk(radius: int, alias_blur: float, dtype=np.float32) -> np.ndarray:
    """Normalised aliased disk, Gaussian-smoothed (imagecorruptions' `disk`)."""
    if radius <= 8:
        coords = np.arange(-8, 8 + 1)
        ksize = (3, 3)
    else:
        coords = np.arange(-radius, radius + 1)
        ksize = (5, 5)
    xx, yy = np.meshgrid(coords, coords)
    aliased = np.array((xx**2 + yy**2) <= radius**2, dtype=dtype)
    aliased /= np.sum(aliased)
    return cv2.GaussianBlur(aliased, ksize=ksize, sigmaX=alias_blur)


def defocus_blur(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    radius, alias = PARAMS["defocus_blur"][severity - 1]
    kernel = disk(radius=radius, alias_blur=alias)
    # one call filters the three channels independently, like the reference's loop
    return np.clip(cv2.filter2D(x / 255.0, -1, kernel), 0, 1) * 255


def glass_blur(x: np.ndarray, severity: int, rng) -> np.ndarray:
    from . import _kernels

    sigma, delta, iterations = PARAMS["glass_blur"][severity - 1]
    h, w = x.shape[:2]
    blurred = np.uint8(gaussian(x / 255.0, sigma) * 255)
    n = _kernels.glass_n_draws(h, w, delta, iterations)
    offsets = integers(rng, -delta, delta, size=(n,))  # (dx, dy) pairs, in the reference's order
    src = _kernels.glass_displacement(offsets.astype(np.int64), h, w, delta, iterations)
    displaced = np.take(blurred.reshape(h * w, -1), src, axis=0).reshape(x.shape)
    return np.clip(gaussian(displaced / 255.0, sigma), 0, 1) * 255


def motion_blur(x: np.ndarray, severity: int, rng) -> np.ndarray:
    radius, sigma = PARAMS["motion_blur"][severity - 1]
    angle = rng.uniform(-45, 45)
    return np.clip(_motion_blur(x, radius=radius, sigma=sigma, angle=angle), 0, 255)


def zoom_geometry(h: int, w: int, factors) -> np.ndarray:
    """Per zoom factor: the reference's centre crop (top, left, height, width)
    and scipy.ndimage.zoom's output size round(crop * factor)."""
    rows = []
    for z in factors:
        ch0 = int(np.ceil(h / float(z)))
        ch1 = int(np.ceil(w / float(z)))
        rows.append(((h - ch0) // 2, (w - ch1) // 2, ch0, ch1, int(round(ch0 * z)), int(round(ch1 * z))))
    return np.array(rows, dtype=np.int64)


def zoom_blur(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    from . import _kernels

    factors = zoom_factors(severity)
    h, w = x.shape[:2]
    x = (x / 255.0).astype(np.float32)
    out = _kernels.zoom_accumulate(x, zoom_geometry(h, w, factors))
    x = (x + out) / (len(factors) + 1)
    return np.clip(x, 0, 1) * 255
