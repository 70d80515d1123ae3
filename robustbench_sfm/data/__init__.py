"""Datasets: the embedded synthetic world and loaders for KITTI, DDAD and folders.

All return `Sample`s (sample.py); `open_dataset(spec, split)` picks the loader.
"""
from .spec import DATASET_KINDS, open_dataset, parse_spec

# sample.py needs torch: loaded on first use, so `rbsfm datasets` (spec.py) stays light
_LAZY = ("Sample", "collate_samples", "make_loader", "relative_pose")


def __getattr__(name: str):
    if name in _LAZY:
        from . import sample

        return getattr(sample, name)
    raise AttributeError(f"module 'robustbench_sfm.data' has no attribute {name!r}")


__all__ = ["DATASET_KINDS", "Sample", "collate_samples", "make_loader", "open_dataset", "parse_spec", "relative_pose"]
