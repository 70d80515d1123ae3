"""Dataset specs (`synthetic`, `kitti:/path`, ...) and `open_dataset`."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ..errors import InputError, unknown_name


@dataclass(frozen=True)
class DatasetKind:
    name: str
    description: str
    needs: str  # what must be on disk
    splits: tuple[str, ...]
    protocol: str  # default depth protocol


DATASET_KINDS: dict[str, DatasetKind] = {
    k.name: k
    for k in (
        DatasetKind(
            "synthetic",
            "embedded procedural driving world with exact depth, pose and K (the default)",
            "nothing: generated deterministically and cached in the user cache folder",
            ("train", "val", "test", "odom"),
            "kitti_eigen",
        ),
        DatasetKind(
            "kitti",
            "KITTI raw, Eigen-style split (Monodepth2 split file via --split-file)",
            "<date>/<date>_drive_NNNN_sync/image_02/data/*.png|jpg, velodyne_points/data/*.bin, "
            "<date>/calib_cam_to_cam.txt + calib_velo_to_cam.txt; eigen_benchmark GT in "
            "proj_depth/groundtruth/image_02/*.png",
            ("test", "train", "val"),
            "kitti_eigen",
        ),
        DatasetKind(
            "kitti-odom",
            "KITTI odometry sequences for t_err / r_err",
            "sequences/NN/image_2/*.png, sequences/NN/calib.txt, poses/NN.txt",
            ("09", "10", "test", "train"),
            "kitti_eigen",
        ),
        DatasetKind(
            "ddad",
            "DDAD (DGP layout), front camera CAMERA_01, LiDAR-projected depth, 0-200 m",
            "ddad.json, <scene>/scene_*.json, <scene>/rgb/CAMERA_01/*.png, "
            "<scene>/point_cloud/LIDAR/*.npz, <scene>/calibration/*.json",
            ("val", "robust11", "train"),
            "ddad",
        ),
        DatasetKind(
            "folder",
            "your own images + depth (+ optional K, poses)",
            "images/*.png|jpg, depth/<stem>.npy or 16-bit depth/<stem>.png (with depth_scale), "
            "optional K.txt / intrinsics.json and poses.txt",
            ("test",),
            "kitti_eigen",
        ),
    )
}


def parse_spec(spec: str) -> tuple[str, Optional[Path]]:
    """'synthetic' -> ('synthetic', None); 'kitti:/data/kitti' -> ('kitti', Path)."""
    kind, sep, path = spec.partition(":")
    if kind not in DATASET_KINDS:
        raise unknown_name("dataset", kind, DATASET_KINDS)
    if kind == "synthetic":
        return kind, Path(path) if path else None
    if not sep or not path:
        raise InputError(f"dataset spec {spec!r}: {kind} needs a path, e.g. {kind}:/data/{kind}")
    p = Path(path).expanduser()
    if not p.exists():
        raise InputError(f"dataset spec {spec!r}: path {p} does not exist")
    return kind, p
