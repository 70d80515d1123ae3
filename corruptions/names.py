"""The corruptions' names and groups, and nothing else: plain data that listing
(`rbsfm suites`, the suite definitions) reads without importing numpy or OpenCV."""
from __future__ import annotations

#: imagecorruptions' canonical order
NAMES: tuple[str, ...] = (
    "gaussian_noise", "shot_noise", "impulse_noise",
    "defocus_blur", "glass_blur", "motion_blur", "zoom_blur",
    "snow", "frost", "fog", "brightness",
    "contrast", "elastic_transform", "pixelate", "jpeg_compression",
)
GROUPS: dict[str, tuple[str, ...]] = {
    "noise": NAMES[0:3], "blur": NAMES[3:7], "weather": NAMES[7:11], "digital": NAMES[11:15],
}
#: RoboDepth's three beyond the 15 (robodepth.py)
EXTRA_NAMES: tuple[str, ...] = ("dark", "color_quant", "iso_noise")
#: KITTI-C's 18, in RoboDepth's leaderboard order (weather & lighting, sensor & movement, data & processing)
KITTI_C_NAMES: tuple[str, ...] = (
    "brightness", "dark", "fog", "frost", "snow", "contrast",
    "defocus_blur", "glass_blur", "motion_blur", "zoom_blur", "elastic_transform", "color_quant",
    "gaussian_noise", "impulse_noise", "shot_noise", "iso_noise", "pixelate", "jpeg_compression",
)
SEVERITIES = (1, 2, 3, 4, 5)
#: corruptions whose output depends on `rng`
RANDOM = frozenset({
    "gaussian_noise", "shot_noise", "impulse_noise", "glass_blur", "motion_blur",
    "snow", "frost", "fog", "elastic_transform", "dark", "iso_noise",
})
#: the depth-aware corruptions (depth_aware.py)
DEPTH_NAMES: tuple[str, ...] = ("fog_3d", "near_focus", "far_focus", "xy_motion_blur_layered", "z_motion_blur_layered")
#: the 2D corruption each one is the depth-aware counterpart of (for side-by-side reports)
COUNTERPART = {"fog_3d": "fog", "near_focus": "defocus_blur", "far_focus": "defocus_blur",
               "xy_motion_blur_layered": "motion_blur", "z_motion_blur_layered": "zoom_blur"}
