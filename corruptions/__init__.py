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
from .batch import corrupt_batch, image_rng
from .core import EXTRA_NAMES, GROUPS, KITTI_C_NAMES, NAMES, RANDOM, SEVERITIES, corrupt
from .depth_aware import DEPTH_NAMES, corrupt_depth_aware
from .params import PARAMS, params_hash

__all__ = ["NAMES", "EXTRA_NAMES", "KITTI_C_NAMES", "DEPTH_NAMES", "GROUPS", "RANDOM", "SEVERITIES", "PARAMS",
           "corrupt", "corrupt_depth_aware", "corrupt_batch", "image_rng", "params_hash"]
