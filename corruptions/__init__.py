"""The 15 ImageNet-C corruptions of bethgelab imagecorruptions 1.1.2, on uint8
HxWx3 RGB images: the same algorithms and parameters, fixed for a current
stack, seeded only through an explicit generator, and fast; RoboDepth's three
extras (`dark`, `color_quant`, `iso_noise`: KITTI-C's 18 with the 15); and,
in `corruptions.depth_aware`, corruptions that read the image's depth.

    from corruptions import NAMES, corrupt
    out = corrupt(image, "fog", severity=5, rng=1234)

This package knows nothing of datasets or models (it never imports robustbench_sfm): the
depth-aware ones take a depth map from the caller.
"""
from .names import COUNTERPART, DEPTH_NAMES, EXTRA_NAMES, GROUPS, KITTI_C_NAMES, NAMES, RANDOM, SEVERITIES

# the functions (numpy, OpenCV, numba) load on first use: listing the names imports nothing heavy
_LAZY = {"corrupt_batch": "batch", "image_rng": "batch", "corrupt": "core", "corrupt_depth_aware": "depth_aware",
         "PARAMS": "params", "params_hash": "params"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'corruptions' has no attribute {name!r}")

__all__ = ["NAMES", "EXTRA_NAMES", "KITTI_C_NAMES", "DEPTH_NAMES", "COUNTERPART", "GROUPS", "RANDOM", "SEVERITIES",
           "PARAMS",
           "corrupt", "corrupt_depth_aware", "corrupt_batch", "image_rng", "params_hash"]
