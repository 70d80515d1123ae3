"""The 15 ImageNet-C corruptions of bethgelab imagecorruptions 1.1.2, on uint8
HxWx3 RGB images: the same algorithms and parameters, fixed for a current
stack, seeded only through an explicit generator, and fast.

    from corruptions import NAMES, corrupt
    out = corrupt(image, "fog", severity=5, rng=1234)

This package knows nothing of depth or datasets (it never imports robustbench_sfm).
"""
from .batch import corrupt_batch, image_rng
from .core import GROUPS, NAMES, RANDOM, SEVERITIES, corrupt
from .params import PARAMS, params_hash

__all__ = ["NAMES", "GROUPS", "RANDOM", "SEVERITIES", "PARAMS", "corrupt", "corrupt_batch", "image_rng", "params_hash"]
