"""RoboDepth's three corruptions beyond ImageNet-C's 15 (KITTI-C's 18):
`dark`, `color_quant`, `iso_noise` (docs/CORRUPTIONS-3D.md §2,
docs/PROTOCOLS.md §7.6), re-implemented from their description.

Same conventions as the 15: uint8 HxWx3 in, float values in [0, 255] out
(``corrupt`` truncates to uint8, as RoboDepth's ``np.uint8`` does), every
random draw from the explicit generator, Poisson before Gaussian.
"""
from __future__ import annotations

import numpy as np

#: severity tables (index severity - 1)
ROBODEPTH_PARAMS: dict[str, list] = {
    # dark: imadjust's upper bound c (gamma 2), Poisson photons, Gaussian sigma on [0, 1].
    # RoboDepth's noise grows with severity (3DCC's low_light always uses level 3's).
    "dark": [(0.60, 600, 0.008), (0.50, 250, 0.012), (0.40, 120, 0.018), (0.30, 50, 0.026), (0.20, 30, 0.038)],
    "color_quant": [5, 4, 3, 2, 1],  # bits kept per channel (PIL posterize, bits = 6 - severity)
    # iso_noise: 25 photons at every severity, then Gaussian 0.7 x ImageNet-C's sigmas (the code's 0.7;
    # RoboDepth's docs/CREATE.md omits it)
    "iso_noise": [(25, 0.7 * s) for s in (0.08, 0.12, 0.18, 0.26, 0.38)],
}
DARK_GAMMA = 2.0


def poisson_gaussian(x: np.ndarray, photons: float, sigma: float, rng) -> np.ndarray:
    """x in [0, 1] -> Poisson(photons * x) / photons, clipped, then + N(0, sigma), clipped."""
    x = np.clip(rng.poisson(x * photons) / float(photons), 0.0, 1.0)
    return np.clip(x + rng.normal(size=x.shape, scale=sigma), 0.0, 1.0)


def dark_map(x: np.ndarray, severity: int) -> np.ndarray:
    """The noise-free part of `dark`: ((x - min) / (max - min)) ** 2 * c on [0, 1],
    min and max over the whole image (all channels), as RoboDepth's imadjust."""
    c = ROBODEPTH_PARAMS["dark"][severity - 1][0]
    lo, hi = float(x.min()), float(x.max())
    scaled = (x - lo) / (hi - lo) if hi > lo else np.zeros_like(x)
    return scaled**DARK_GAMMA * c


def dark(x: np.ndarray, severity: int, rng) -> np.ndarray:
    _, photons, sigma = ROBODEPTH_PARAMS["dark"][severity - 1]
    return poisson_gaussian(dark_map(x / 255.0, severity), photons, sigma, rng) * 255


def color_quant(x: np.ndarray, severity: int, _rng=None) -> np.ndarray:
    """Keep the top `bits` bits of every channel value (PIL ImageOps.posterize)."""
    bits = ROBODEPTH_PARAMS["color_quant"][severity - 1]
    mask = np.uint8((0xFF << (8 - bits)) & 0xFF)
    return np.bitwise_and(x, mask)


def iso_noise(x: np.ndarray, severity: int, rng) -> np.ndarray:
    photons, sigma = ROBODEPTH_PARAMS["iso_noise"][severity - 1]
    return poisson_gaussian(x / 255.0, photons, sigma, rng) * 255
