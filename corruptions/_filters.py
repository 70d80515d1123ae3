"""Fast equivalents of the image operations imagecorruptions builds on.

Each helper reproduces one reference operation (same formula, boundary rule
and output size) with a faster kernel; the fidelity tests hold them to the
reference outputs.
"""
from __future__ import annotations

import math

import cv2
import numpy as np


def gaussian(img: np.ndarray, sigma, *, mode: str = "nearest", truncate: float = 4.0) -> np.ndarray:
    """skimage.filters.gaussian / scipy.ndimage.gaussian_filter over the two
    spatial axes (channels untouched), via OpenCV's separable filter.

    scipy's kernel radius is int(truncate * sigma + 0.5) and its kernel is the
    normalised sampled Gaussian, which is what cv2 builds for an explicit size.
    Border modes: scipy 'nearest' = cv2 REPLICATE, scipy 'reflect' = cv2 REFLECT.
    """
    sy, sx = (float(sigma), float(sigma)) if np.isscalar(sigma) else map(float, sigma)
    ry, rx = int(truncate * sy + 0.5), int(truncate * sx + 0.5)
    border = {"nearest": cv2.BORDER_REPLICATE, "reflect": cv2.BORDER_REFLECT}[mode]
    kx = cv2.getGaussianKernel(2 * rx + 1, sx, cv2.CV_64F)
    ky = cv2.getGaussianKernel(2 * ry + 1, sy, cv2.CV_64F)
    return cv2.sepFilter2D(img, cv2.CV_64F, kx, ky, borderType=border)


def zoom_align_corners(img: np.ndarray, factor: float) -> np.ndarray:
    """scipy.ndimage.zoom(img, (factor, factor, 1), order=1): output size
    round(n * factor), linear interpolation with the end-aligned mapping
    src = dst * (n_in - 1) / (n_out - 1), i.e. bilinear with align_corners=True.
    An HxWxC array viewed as NCHW is torch's channels-last layout, its fast path."""
    import torch
    import torch.nn.functional as F

    squeeze = img.ndim == 2
    if squeeze:
        img = img[..., None]
    h, w = img.shape[:2]
    out_h, out_w = int(round(h * factor)), int(round(w * factor))
    t = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1)[None]
    with torch.no_grad():
        z = F.interpolate(t, size=(out_h, out_w), mode="bilinear", align_corners=True)
    z = z[0].permute(1, 2, 0).contiguous().numpy()
    return z[..., 0] if squeeze else z


def clipped_zoom(img: np.ndarray, factor: float) -> np.ndarray:
    """The reference's centre crop of size ceil(n / factor), zoomed back up."""
    ch0 = int(np.ceil(img.shape[0] / float(factor)))
    top0 = (img.shape[0] - ch0) // 2
    ch1 = int(np.ceil(img.shape[1] / float(factor)))
    top1 = (img.shape[1] - ch1) // 2
    return zoom_align_corners(img[top0 : top0 + ch0, top1 : top1 + ch1], factor)


def motion_offsets(radius: int, sigma: float, angle: float, shape) -> tuple[list[int], list[int], np.ndarray]:
    """Pixel offsets and weights of imagecorruptions' motion kernel (a NumPy
    port of ImageMagick's): width 2r+1, Gaussian weights, a line at `angle`.
    Stops where the reference stops (an offset as large as the image)."""
    width = radius * 2 + 1
    k = np.exp(-(np.arange(width) ** 2) / (2 * sigma**2)) / (np.sqrt(2 * np.pi) * sigma)
    k = k / np.sum(k)
    point = (width * np.sin(np.deg2rad(angle)), width * np.cos(np.deg2rad(angle)))
    hypot = math.hypot(point[0], point[1])
    dys, dxs = [], []
    for i in range(width):
        dy = -math.ceil(((i * point[0]) / hypot) - 0.5)
        dx = -math.ceil(((i * point[1]) / hypot) - 0.5)
        if abs(dy) >= shape[0] or abs(dx) >= shape[1]:
            break
        dys.append(dy)
        dxs.append(dx)
    return dys, dxs, k[: len(dys)]


def motion_blur(x: np.ndarray, radius: int, sigma: float, angle: float, dtype=np.float32) -> np.ndarray:
    """Sum of edge-clamped shifted copies, sum_i k_i * x[clamp(y - dy_i), clamp(x - dx_i)]
    (the reference's `shift` + accumulate loop), using views of one padded copy."""
    dys, dxs, k = motion_offsets(radius, sigma, angle, x.shape)
    h, w = x.shape[:2]
    if not dys:
        return np.zeros(x.shape, dtype=dtype)
    py, px = max(abs(d) for d in dys), max(abs(d) for d in dxs)
    pad = ((py, py), (px, px)) + ((0, 0),) * (x.ndim - 2)
    padded = np.pad(x.astype(dtype, copy=False), pad, mode="edge")
    out = np.zeros(x.shape, dtype=dtype)
    for dy, dx, ki in zip(dys, dxs, k, strict=True):
        view = padded[py - dy : py - dy + h, px - dx : px - dx + w]
        out = cv2.scaleAdd(view, float(ki), out)
    return out
