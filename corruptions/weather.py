"""Weather corruptions: snow, frost, fog, brightness (imagecorruptions' grouping)."""
from __future__ import annotations

import cv2
import numpy as np

from ._filters import clipped_zoom, motion_blur
from ._rng import integers
from .params import PARAMS
from .textures import frost_rescaled


def snow(x: np.ndarray, severity: int, rng) -> np.ndarray:
    mean, std, zoom, threshold, blur_r, blur_s, blend = PARAMS["snow"][severity - 1]
    h, w = x.shape[:2]
    x = np.array(x, dtype=np.float32) / 255.0
    layer = rng.normal(size=(h, w), loc=mean, scale=std)
    layer = clipped_zoom(layer[..., np.newaxis], zoom)
    layer[layer < threshold] = 0
    layer = np.clip(layer.squeeze(), 0, 1)
    layer = motion_blur(layer, radius=blur_r, sigma=blur_s, angle=rng.uniform(-135, -45), dtype=np.float64)
    # the reference rounds the snow layer to 8 bits, then crops it to the image
    layer = (np.round(layer * 255).astype(np.uint8) / 255.0)[:h, :w, np.newaxis]
    gray = cv2.cvtColor(x, cv2.COLOR_RGB2GRAY).reshape(h, w, 1)
    x = blend * x + (1 - blend) * np.maximum(x, gray * 1.5 + 0.5)
    return np.clip(x + layer + np.rot90(layer, k=2), 0, 1) * 255


def frost(x: np.ndarray, severity: int, rng) -> np.ndarray:
    image_w, frost_w = PARAMS["frost"][severity - 1]
    h, w = x.shape[:2]
    idx = integers(rng, 0, 5)  # frost6 is never chosen, as in the reference
    tex = frost_rescaled(int(idx), h, w)
    top = integers(rng, 0, tex.shape[0] - h)
    left = integers(rng, 0, tex.shape[1] - w)
    crop = tex[top : top + h, left : left + w][..., [2, 1, 0]]  # BGR -> RGB
    return np.clip(image_w * x + frost_w * crop, 0, 255)


def plasma_fractal(mapsize: int, wibbledecay: float, rng) -> np.ndarray:
    """Diamond-square height map in [0, 1] (imagecorruptions' plasma_fractal),
    with the same draws in the same order; mapsize must be a power of two."""
    from . import _kernels

    if mapsize < 2 or mapsize & (mapsize - 1):
        raise ValueError(f"mapsize must be a power of two >= 2, got {mapsize}")
    maparray = np.empty((mapsize, mapsize), dtype=np.float64)
    maparray[0, 0] = 0
    stepsize = mapsize
    wibble = 100.0
    while stepsize >= 2:
        n = mapsize // stepsize
        # squares, then both diamond sets: one call draws the same stream as three
        draws = rng.uniform(-wibble, wibble, (3, n, n))
        _kernels.plasma_level(maparray, stepsize, wibble, draws)
        stepsize //= 2
        wibble /= wibbledecay
    maparray -= maparray.min()
    maparray /= maparray.max()
    return maparray


def _next_power_of_2(n: int) -> int:
    return 1 if n == 0 else 2 ** (n - 1).bit_length()


def fog(x: np.ndarray, severity: int, rng) -> np.ndarray:
    thickness, decay = PARAMS["fog"][severity - 1]
    h, w = x.shape[:2]
    map_size = _next_power_of_2(int(max(x.shape)))
    x = x / 255.0
    max_val = x.max()
    x += thickness * plasma_fractal(map_size, decay, rng)[:h, :w][..., np.newaxis]
    return np.clip(x * max_val / (max_val + thickness), 0, 1) * 255


def brightness(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    """HSV V + c (clipped to 1), H and S unchanged: the reference's skimage
    rgb2hsv -> hsv2rgb round trip, fused per pixel with the same formulas."""
    from . import _kernels

    c = PARAMS["brightness"][severity - 1]
    return np.clip(_kernels.hsv_value_shift(x, c), 0, 1) * 255
