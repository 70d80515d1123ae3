"""What every corruption function checks of its input (imported by core.py and depth_aware.py alike, so
neither imports the other)."""
from __future__ import annotations

import numpy as np

from .names import SEVERITIES

MIN_SIZE = 32  # imagecorruptions' minimum height and width


def check_severity(severity) -> int:
    if isinstance(severity, bool) or not isinstance(severity, (int, np.integer)) or severity not in SEVERITIES:
        raise ValueError(f"severity: expected an integer in 1..5, got {severity!r}")
    return int(severity)


def check_image(image) -> np.ndarray:
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image: expected a numpy.ndarray (uint8, HxWx3 RGB), got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image: expected dtype uint8 (values 0-255), got {image.dtype}")
    if image.size == 0:
        raise ValueError(f"image: empty array of shape {image.shape}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image: expected shape HxWx3 (RGB, channels last), got {image.shape}")
    if image.shape[0] < MIN_SIZE or image.shape[1] < MIN_SIZE:
        raise ValueError(
            f"image: height and width must be at least {MIN_SIZE} pixels, got {image.shape[0]}x{image.shape[1]}"
        )
    return np.ascontiguousarray(image)
