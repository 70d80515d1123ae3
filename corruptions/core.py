"""`corrupt`: validate, dispatch to the corruption, cast back to uint8."""
from __future__ import annotations

import difflib
from collections.abc import Callable

import numpy as np

from . import blur, digital, noise, robodepth, weather
from ._rng import RngLike, as_rng
from .checks import MIN_SIZE, check_image, check_severity  # noqa: F401 - also read from here
from .names import DEPTH_NAMES, EXTRA_NAMES, GROUPS, KITTI_C_NAMES, NAMES, RANDOM, SEVERITIES  # noqa: F401

_FUNCS: dict[str, Callable] = {
    "gaussian_noise": noise.gaussian_noise,
    "shot_noise": noise.shot_noise,
    "impulse_noise": noise.impulse_noise,
    "defocus_blur": blur.defocus_blur,
    "glass_blur": blur.glass_blur,
    "motion_blur": blur.motion_blur,
    "zoom_blur": blur.zoom_blur,
    "snow": weather.snow,
    "frost": weather.frost,
    "fog": weather.fog,
    "brightness": weather.brightness,
    "contrast": digital.contrast,
    "elastic_transform": digital.elastic_transform,
    "pixelate": digital.pixelate,
    "jpeg_compression": digital.jpeg_compression,
    "dark": robodepth.dark,
    "color_quant": robodepth.color_quant,
    "iso_noise": robodepth.iso_noise,
}
assert tuple(_FUNCS) == NAMES + EXTRA_NAMES and sorted(KITTI_C_NAMES) == sorted(_FUNCS)


def check_name(name) -> str:
    if name not in _FUNCS:
        if name in DEPTH_NAMES:
            raise ValueError(f"name: {name!r} needs the image's depth: corruptions.depth_aware.corrupt_depth_aware")
        allowed = NAMES + EXTRA_NAMES
        close = difflib.get_close_matches(str(name), allowed, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ValueError(f"name: unknown corruption {name!r}.{hint} Allowed: {', '.join(allowed)}")
    return name




def corrupt(image: np.ndarray, name: str, severity: int = 5, rng: RngLike = None) -> np.ndarray:
    """Corrupt a uint8 HxWx3 RGB image; returns uint8 of the same shape.

    The 15: same algorithms and parameters as imagecorruptions 1.1.2; the
    extras (EXTRA_NAMES): RoboDepth's definitions. Every random
    draw comes from ``rng`` (a numpy Generator or an int seed; None means seed
    0), so the same seed gives byte-identical output. Float results are
    truncated to uint8 like the reference's final ``np.uint8(...)``.
    """
    image = check_image(image)
    name = check_name(name)
    severity = check_severity(severity)
    out = _FUNCS[name](image, severity, as_rng(rng))
    return np.asarray(out).astype(np.uint8)
