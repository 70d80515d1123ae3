"""Reading images and depth maps, with errors that name the file."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ..errors import InputError


def read_rgb(path: str | Path) -> np.ndarray:
    """HxWx3 uint8 RGB."""
    path = Path(path)
    try:
        with Image.open(path) as img:
            return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
    except FileNotFoundError:
        raise InputError(f"image {path} does not exist") from None
    except Exception as exc:  # noqa: BLE001 - PIL raises many types for bad files
        raise InputError(f"cannot read image {path}: {exc}") from exc


def read_depth_png(path: str | Path, scale: float = 256.0) -> np.ndarray:
    """16-bit depth PNG (value / scale metres, 0 = no measurement) -> float32 HxW."""
    path = Path(path)
    try:
        with Image.open(path) as img:
            arr = np.asarray(img)
    except FileNotFoundError:
        raise InputError(f"depth map {path} does not exist") from None
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read depth map {path}: {exc}") from exc
    if arr.ndim != 2 or arr.dtype not in (np.uint16, np.int32, np.uint32):
        raise InputError(f"depth map {path}: expected a single-channel 16-bit PNG, got {arr.dtype} {arr.shape}")
    return (arr.astype(np.float32) / float(scale)).astype(np.float32)


def read_depth_npy(path: str | Path) -> np.ndarray:
    path = Path(path)
    try:
        arr = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"depth map {path} does not exist") from None
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read depth map {path}: {exc}") from exc
    arr = np.squeeze(arr)
    if arr.ndim != 2:
        raise InputError(f"depth map {path}: expected an HxW array, got shape {arr.shape}")
    return arr.astype(np.float32)


def read_pose_rows(path: str | Path) -> np.ndarray:
    """KITTI pose text: one row-major 3x4 [R | t] (12 floats) per line -> Nx4x4."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"pose file {path} does not exist")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise InputError(f"{path}:{lineno}: pose values must be numbers") from None
        if len(values) != 12:
            raise InputError(f"{path}:{lineno}: expected 12 numbers (a 3x4 [R|t]), got {len(values)}")
        rows.append(values)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    if rows:
        poses[:, :3, :] = np.asarray(rows).reshape(-1, 3, 4)
    return poses
