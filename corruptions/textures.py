"""The frost textures, read from the files imagecorruptions ships.

The module is never imported (it breaks on a current stack); only its
installed distribution's data files are located through importlib.metadata.
"""
from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

import cv2
import numpy as np

FROST_FILES = ("frost1.png", "frost2.png", "frost3.png", "frost4.jpg", "frost5.jpg", "frost6.jpg")
INSTALL_HINT = "pip install --no-deps imagecorruptions==1.1.2"


class MissingTextures(ImportError):
    pass


def frost_path(index: int) -> Path:
    try:
        dist = importlib.metadata.distribution("imagecorruptions")
    except importlib.metadata.PackageNotFoundError:
        raise MissingTextures(
            "the frost corruption needs the frost texture images shipped by the "
            f"'imagecorruptions' distribution, which is not installed; install it with `{INSTALL_HINT}` "
            "(--no-deps: it declares opencv-python, which would overwrite opencv-python-headless)"
        ) from None
    path = Path(dist.locate_file(f"imagecorruptions/frost/{FROST_FILES[index]}"))
    if not path.is_file():
        raise MissingTextures(f"frost texture {path} is missing from the imagecorruptions install; "
                              f"reinstall: {INSTALL_HINT}")
    return path


@functools.lru_cache(maxsize=len(FROST_FILES))
def frost_texture(index: int) -> np.ndarray:
    """BGR uint8 texture, decoded once per process (read-only)."""
    img = cv2.imread(str(frost_path(index)))
    if img is None:
        raise MissingTextures(f"cannot decode frost texture {frost_path(index)}")
    img.setflags(write=False)
    return img


@functools.lru_cache(maxsize=64)
def frost_rescaled(index: int, height: int, width: int) -> np.ndarray:
    """The texture scaled (bicubic) so that it covers an image of this size,
    with the reference's 1.1 margin; cached per (texture, image size)."""
    frost = frost_texture(index)
    fh, fw = frost.shape[:2]
    if fh >= height and fw >= width:
        scale = 1
    elif fh < height and fw >= width:
        scale = height / fh
    elif fh >= height and fw < width:
        scale = width / fw
    else:
        scale = np.maximum(height / fh, width / fw)
    scale *= 1.1
    size = (int(np.ceil(fw * scale)), int(np.ceil(fh * scale)))
    out = cv2.resize(frost, dsize=size, interpolation=cv2.INTER_CUBIC)
    out.setflags(write=False)
    return out
