"""Datasets: the embedded synthetic world and loaders for KITTI, DDAD and folders."""
from .spec import DATASET_KINDS, parse_spec

__all__ = ["DATASET_KINDS", "parse_spec"]
