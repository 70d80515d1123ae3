"""Reading images and depth maps, with errors that name the file."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ..errors import InputError

#: PIL modes of one channel of grey: converted to RGB as three equal channels (said once per folder)
GREY = ("1", "L", "LA", "I;16", "I;16L", "I;16B", "I;16N", "I")
_SAID_GREY: set[str] = set()


def _to_rgb(img: Image.Image, path: Path) -> np.ndarray:
    """An image of any mode PIL reads as HxWx3 uint8 RGB, each the way its values mean: 16-bit grey
    (PIL's 'I;16*', or 'I' within 0..65535) scaled to 8 bits (v / 257, rounded: an 8-bit image saved as
    16 bits reads back exactly); a palette through its palette; alpha dropped. PIL's own convert('RGB')
    clips 16-bit values at 255 (a 16-bit photo reads as near white), so those are scaled here; a float
    image has no range to scale by and is refused."""
    mode = img.mode
    if mode == "F":
        raise InputError(f"image {path}: a floating-point image (PIL mode F) has no defined range; save it as "
                         "8- or 16-bit PNG / JPEG")
    if mode.startswith("I"):
        arr = np.asarray(img).astype(np.int64)
        if arr.min() < 0 or arr.max() > 65535:
            raise InputError(f"image {path}: 32-bit integer values outside 0..65535 (min {arr.min()}, max "
                             f"{arr.max()}): not a 16-bit image; save it as 8- or 16-bit PNG")
        grey = np.round(arr / 257.0).astype(np.uint8)
        rgb = np.repeat(grey[..., None], 3, axis=2)
    else:
        rgb = np.asarray(img.convert("RGB"), dtype=np.uint8).copy()
    if mode in GREY and str(path.parent) not in _SAID_GREY:
        _SAID_GREY.add(str(path.parent))
        import warnings

        warnings.warn(f"{path.parent}: grey-scale images (e.g. {path.name}, mode {mode}) are read as RGB with three "
                      "equal channels", stacklevel=3)
    return rgb


def read_rgb(path: str | Path) -> np.ndarray:
    """HxWx3 uint8 RGB, from any 8- or 16-bit image (`_to_rgb`)."""
    path = Path(path)
    try:
        with Image.open(path) as img:
            img.load()
            return _to_rgb(img, path)
    except InputError:
        raise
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


def checked_depth(arr: np.ndarray, path: Path) -> np.ndarray:
    """GT depth as float32, refused (naming the file and the counts) where a value is NaN, infinite or
    negative: such a value is no measurement of depth, and silently dropping it moves the image's score
    (a NaN block took one image's RMSE from 8.60 to 4.24 m). 0 stays 'no measurement'."""
    arr = arr.astype(np.float32)
    nan, inf, neg = int(np.isnan(arr).sum()), int(np.isinf(arr).sum()), int((arr < 0).sum())
    if nan or inf or neg:
        what = ", ".join(f"{n} {w}" for n, w in ((nan, "NaN"), (inf, "infinite"), (neg, "negative")) if n)
        raise InputError(f"depth map {path}: {what} value(s) of {arr.size}; GT depth is metres > 0, and 0 where there "
                         "is no measurement: write 0 there")
    return arr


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
    if not np.issubdtype(arr.dtype, np.number):
        raise InputError(f"depth map {path}: expected numbers, got {arr.dtype}")
    return checked_depth(arr, path)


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
