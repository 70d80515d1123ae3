"""Datasets: the embedded synthetic world and loaders for KITTI, DDAD and folders.

All return `Sample`s (sample.py); `open_dataset(spec, split)` picks the loader.
"""
from .sample import Sample, collate_samples, make_loader, relative_pose
from .spec import DATASET_KINDS, open_dataset, parse_spec

__all__ = ["DATASET_KINDS", "Sample", "collate_samples", "make_loader", "open_dataset", "parse_spec", "relative_pose"]
