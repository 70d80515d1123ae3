"""Noise corruptions: gaussian, shot (Poisson), impulse (salt & pepper).

Each takes a uint8 HxWx3 image and returns float values in [0, 255]
(``corrupt`` truncates them to uint8, as imagecorruptions does).
"""
from __future__ import annotations

import numpy as np

from .params import PARAMS


def gaussian_noise(x: np.ndarray, severity: int, rng) -> np.ndarray:
    c = PARAMS["gaussian_noise"][severity - 1]
    x = x / 255.0
    return np.clip(x + rng.normal(size=x.shape, scale=c), 0, 1) * 255


def shot_noise(x: np.ndarray, severity: int, rng) -> np.ndarray:
    c = PARAMS["shot_noise"][severity - 1]
    x = x / 255.0
    return np.clip(rng.poisson(x * c) / float(c), 0, 1) * 255


def impulse_noise(x: np.ndarray, severity: int, rng) -> np.ndarray:
    """skimage.util.random_noise(mode='s&p', amount=c) with its default
    salt_vs_pepper 0.5: every value (per channel) is flipped with probability
    c, to 1 or 0 with equal odds. The reference draws from fresh OS entropy;
    here the two Bernoulli fields come from `rng`, in skimage's order."""
    c = PARAMS["impulse_noise"][severity - 1]
    out = x / 255.0
    flipped = rng.random(x.shape) <= c
    salted = rng.random(x.shape) <= 0.5
    out[flipped & salted] = 1.0
    out[flipped & ~salted] = 0.0
    return out * 255
