"""Severity tables of imagecorruptions 1.1.2 (bethgelab), severities 1..5.

One place for every constant, so a change is visible and the table hash on
result cards (`params_hash`) changes with it.
"""
from __future__ import annotations

import hashlib
import json

import numpy as np

PARAMS: dict[str, list] = {
    "gaussian_noise": [0.08, 0.12, 0.18, 0.26, 0.38],  # sigma on [0, 1]
    "shot_noise": [60, 25, 12, 5, 3],  # photons
    "impulse_noise": [0.03, 0.06, 0.09, 0.17, 0.27],  # s&p amount
    "defocus_blur": [(3, 0.1), (4, 0.5), (6, 0.5), (8, 0.5), (10, 0.5)],  # disk radius, alias blur
    "glass_blur": [(0.7, 1, 2), (0.9, 2, 1), (1, 2, 3), (1.1, 3, 2), (1.5, 4, 2)],  # sigma, max delta, iterations
    "motion_blur": [(10, 3), (15, 5), (15, 8), (15, 12), (20, 15)],  # radius, sigma
    "zoom_blur": [(1, 1.11, 0.01), (1, 1.16, 0.01), (1, 1.21, 0.02), (1, 1.26, 0.02), (1, 1.31, 0.03)],
    "snow": [
        (0.1, 0.3, 3, 0.5, 10, 4, 0.8),
        (0.2, 0.3, 2, 0.5, 12, 4, 0.7),
        (0.55, 0.3, 4, 0.9, 12, 8, 0.7),
        (0.55, 0.3, 4.5, 0.85, 12, 8, 0.65),
        (0.55, 0.3, 2.5, 0.85, 12, 12, 0.55),
    ],  # mean, std, zoom, threshold, blur radius, blur sigma, blend
    "frost": [(1, 0.4), (0.8, 0.6), (0.7, 0.7), (0.65, 0.7), (0.6, 0.75)],  # image weight, frost weight
    "fog": [(1.5, 2), (2.0, 2), (2.5, 1.7), (2.5, 1.5), (3.0, 1.4)],  # thickness, wibble decay
    "brightness": [0.1, 0.2, 0.3, 0.4, 0.5],  # added to HSV V
    "contrast": [0.4, 0.3, 0.2, 0.1, 0.05],  # factor
    "elastic_transform": [250 * 0.05, 250 * 0.065, 250 * 0.085, 250 * 0.1, 250 * 0.12],  # alpha
    "pixelate": [0.6, 0.5, 0.4, 0.3, 0.25],  # scale
    "jpeg_compression": [25, 18, 15, 10, 7],  # quality
}


def zoom_factors(severity: int) -> np.ndarray:
    start, stop, step = PARAMS["zoom_blur"][severity - 1]
    return np.arange(start, stop, step)  # the same float arange as the reference


def params_hash(name: str | None = None) -> str:
    """Short hash of the severity table a corruption reads, recorded with
    results: the 15's (PARAMS; also for name None), RoboDepth's extras' or
    the depth-aware ones' (with the fog normaliser)."""
    from .depth_aware import DEPTH_NAMES, params_hash_3d
    from .robodepth import ROBODEPTH_PARAMS

    if name in DEPTH_NAMES:
        return params_hash_3d()
    table = ROBODEPTH_PARAMS if name in ROBODEPTH_PARAMS else PARAMS
    blob = json.dumps(table, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]
