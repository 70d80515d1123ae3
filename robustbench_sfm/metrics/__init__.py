"""Depth, pose and intrinsics metrics."""
from .depth import (
    METRIC_NAMES,
    PROTOCOLS,
    DepthProtocol,
    depth_errors,
    garg_crop_mask,
    get_protocol,
    per_image_depth_errors,
    resize_depth,
)
from .intrinsics import intrinsics_errors
from .pose import (
    chain_relative_poses,
    five_frame_ate,
    kitti_odometry_errors,
    odometry_segment_errors,
    pooled_odometry_errors,
)

__all__ = [
    "METRIC_NAMES", "PROTOCOLS", "DepthProtocol", "depth_errors", "garg_crop_mask", "get_protocol",
    "per_image_depth_errors", "resize_depth", "intrinsics_errors", "chain_relative_poses",
    "five_frame_ate", "pooled_odometry_errors",
    "kitti_odometry_errors", "odometry_segment_errors",
]
