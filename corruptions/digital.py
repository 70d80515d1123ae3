"""Digital corruptions: contrast, elastic transform, pixelate, JPEG."""
from __future__ import annotations

from io import BytesIO

import numpy as np
from PIL import Image

from ._filters import gaussian
from .params import PARAMS


def contrast(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    c = PARAMS["contrast"][severity - 1]
    x = x / 255.0
    means = np.mean(x, axis=(0, 1), keepdims=True)
    return np.clip((x - means) * c + means, 0, 1) * 255


def elastic_transform(x: np.ndarray, severity: int, rng) -> np.ndarray:
    """The bethgelab variant (not ImageNet-C's affine + elastic): smoothed
    uniform displacements, sigma 1% of (H, W), max 0.5% of H, scaled by alpha,
    sampled bilinearly with reflection at the borders."""
    alpha = PARAMS["elastic_transform"][severity - 1]
    image = np.array(x, dtype=np.float32) / 255.0
    h, w = image.shape[:2]
    sigma = np.array((h, w)) * 0.01
    max_d = h * 0.005  # the reference uses the height for both directions
    def field():
        return (gaussian(rng.uniform(-max_d, max_d, size=(h, w)), sigma, mode="reflect", truncate=3)
                * alpha).astype(np.float32)

    dx = field()  # drawn in this order: dx, then dy (the reference's order of draws)
    dy = field()
    from . import _kernels

    rows = np.arange(h)[:, None] + dy  # float64 coordinates, as in the reference
    cols = np.arange(w)[None, :] + dx
    return np.clip(_kernels.bilinear_reflect(image, rows, cols), 0, 1) * 255


def pixelate(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    c = PARAMS["pixelate"][severity - 1]
    h, w = x.shape[:2]
    img = Image.fromarray(x)
    img = img.resize((int(w * c), int(h * c)), Image.Resampling.BOX)
    return np.asarray(img.resize((w, h), Image.Resampling.NEAREST))


def jpeg_compression(x: np.ndarray, severity: int, _rng) -> np.ndarray:
    quality = PARAMS["jpeg_compression"][severity - 1]
    buf = BytesIO()
    Image.fromarray(x).save(buf, "JPEG", quality=quality)
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))
