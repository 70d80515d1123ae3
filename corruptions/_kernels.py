"""Compiled (numba) inner loops of the corruptions that NumPy cannot vectorise
exactly or fast enough. Each reproduces a reference operation with the same
float64 arithmetic in the same order (no fast-math), so outputs match the
reference bit for bit or to float32 rounding; the fidelity tests check it.

numba is a dependency for these loops: glass blur's displacement is an
inherently sequential per-pixel loop (0.2-5 s per image in Python), and the
fused loops below turn the rest of the suite from ~0.25 s into ~0.1 s.
This module is imported on first use; numba caches the machine code on disk.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


# ---------------------------------------------------------------- glass blur
@njit(cache=True, nogil=True)
def glass_displacement(offsets, height, width, delta, iterations):
    """Flat source index of every pixel after imagecorruptions' local pixel
    "swaps". Visiting (h, w) from the bottom-right corner, the reference runs
    ``x[h, w], x[h', w'] = x[h', w'], x[h, w]`` on an HxWx3 array; the right
    side holds views, so it copies x[h', w'] into x[h, w] and leaves x[h', w']
    as it was. Only positions move, so the loop runs on an index map."""
    src = np.arange(height * width)
    k = 0
    for _ in range(iterations):
        for h in range(height - delta, delta, -1):
            for w in range(width - delta, delta, -1):
                dx = offsets[k]
                dy = offsets[k + 1]
                k += 2
                src[h * width + w] = src[(h + dy) * width + (w + dx)]
    return src


def glass_n_draws(height: int, width: int, delta: int, iterations: int) -> int:
    """Random integers the reference draws: (dx, dy) per visited pixel."""
    return 2 * iterations * max(0, height - 2 * delta) * max(0, width - 2 * delta)


# ---------------------------------------------------------------- fog
@njit(cache=True, nogil=True)
def plasma_level(m, stepsize, wibble, draws):
    """One diamond-square level of imagecorruptions' plasma_fractal, in place.
    ``draws`` are the level's three U(-wibble, wibble) fields (squares, then
    the two diamond sets), drawn in the reference's order. Wrapping indices
    reproduce its np.roll; sums keep the reference's grouping."""
    size = m.shape[0]
    n = size // stepsize
    half = stepsize // 2
    for i in range(n):  # squares: centres from the four corners
        i1 = i + 1 if i + 1 < n else 0
        for j in range(n):
            j1 = j + 1 if j + 1 < n else 0
            a = m[i * stepsize, j * stepsize] + m[i1 * stepsize, j * stepsize]
            b = m[i * stepsize, j1 * stepsize] + m[i1 * stepsize, j1 * stepsize]
            m[i * stepsize + half, j * stepsize + half] = (a + b) / 4 + wibble * draws[0, i, j]
    for i in range(n):  # diamonds on the corner rows
        im = i - 1 if i > 0 else n - 1
        for j in range(n):
            j1 = j + 1 if j + 1 < n else 0
            dr = m[i * stepsize + half, j * stepsize + half] + m[im * stepsize + half, j * stepsize + half]
            ul = m[i * stepsize, j * stepsize] + m[i * stepsize, j1 * stepsize]
            m[i * stepsize, j * stepsize + half] = (dr + ul) / 4 + wibble * draws[1, i, j]
    for i in range(n):  # diamonds on the centre rows
        i1 = i + 1 if i + 1 < n else 0
        for j in range(n):
            jm = j - 1 if j > 0 else n - 1
            dr = m[i * stepsize + half, j * stepsize + half] + m[i * stepsize + half, jm * stepsize + half]
            ul = m[i * stepsize, j * stepsize] + m[i1 * stepsize, j * stepsize]
            m[i * stepsize + half, j * stepsize] = (dr + ul) / 4 + wibble * draws[2, i, j]


# ---------------------------------------------------------------- zoom blur
@njit(cache=True, nogil=True)
def _zoom_accumulate_flat(x2, channels, geometry):
    h, wc = x2.shape
    w = wc // channels
    out = np.zeros((h, wc), dtype=np.float32)
    ia = np.empty(wc, dtype=np.int64)
    ib = np.empty(wc, dtype=np.int64)
    tw = np.empty(wc)
    for k in range(geometry.shape[0]):
        top0, top1, ch0, ch1, out0, out1 = geometry[k]
        zy = (ch0 - 1) / (out0 - 1) if out0 > 1 else 1.0
        zx = (ch1 - 1) / (out1 - 1) if out1 > 1 else 1.0
        for j in range(w):
            cx = j * zx
            x0 = int(math.floor(cx))
            a = top1 + min(x0, ch1 - 1)
            b = top1 + min(x0 + 1, ch1 - 1)
            for ch in range(channels):
                ia[j * channels + ch] = a * channels + ch
                ib[j * channels + ch] = b * channels + ch
                tw[j * channels + ch] = cx - x0
        rows = np.empty((ch0, wc))
        for r in range(ch0):  # along x, once per source row
            src = x2[top0 + r]
            dst = rows[r]
            for q in range(wc):
                t = tw[q]
                dst[q] = (1.0 - t) * src[ia[q]] + t * src[ib[q]]
        for i in range(h):  # along y, between two interpolated rows
            cy = i * zy
            y0 = int(math.floor(cy))
            ty = cy - y0
            ra = rows[min(y0, ch0 - 1)]
            rb = rows[min(y0 + 1, ch0 - 1)]
            o = out[i]
            for q in range(wc):
                o[q] += np.float32((1.0 - ty) * ra[q] + ty * rb[q])
    return out


def zoom_accumulate(x: np.ndarray, geometry: np.ndarray) -> np.ndarray:
    """Sum over zoom factors of scipy.ndimage.zoom(crop, (z, z, 1), order=1)
    cropped to the image, as float32 layers added in float32 like the
    reference. geometry rows: (top0, top1, crop_h, crop_w, out_h, out_w).
    Coordinates are end-aligned: src = dst * (crop - 1) / (out - 1). The loop
    is separable (x once per source row, then y between two rows: the same
    arithmetic as per-pixel bilinear) and runs on HxW*C rows."""
    h, w, c = x.shape
    flat = np.ascontiguousarray(x).reshape(h, w * c)
    return _zoom_accumulate_flat(flat, c, geometry).reshape(h, w, c)


# ---------------------------------------------------------------- elastic
@njit(cache=True, nogil=True)
def _reflect(i, n):
    # scipy 'reflect': half-sample symmetric extension, period 2n
    if n == 1:
        return 0
    i = i % (2 * n)
    if i >= n:
        i = 2 * n - 1 - i
    return i


@njit(cache=True, nogil=True)
def bilinear_reflect(img, rows, cols):
    """scipy.ndimage.map_coordinates(img, (rows, cols, channel), order=1,
    mode='reflect') for an HxWxC image at HxW coordinates, computed in
    float64 and stored in the image dtype."""
    h, w, c = img.shape
    oh, ow = rows.shape
    out = np.empty((oh, ow, c), dtype=img.dtype)
    for i in range(oh):
        for j in range(ow):
            cy = rows[i, j]
            cx = cols[i, j]
            y0 = int(math.floor(cy))
            x0 = int(math.floor(cx))
            ty = cy - y0
            tx = cx - x0
            ya, yb = _reflect(y0, h), _reflect(y0 + 1, h)
            xa, xb = _reflect(x0, w), _reflect(x0 + 1, w)
            for ch in range(c):
                top = (1.0 - tx) * img[ya, xa, ch] + tx * img[ya, xb, ch]
                bottom = (1.0 - tx) * img[yb, xa, ch] + tx * img[yb, xb, ch]
                out[i, j, ch] = (1.0 - ty) * top + ty * bottom
    return out


# ---------------------------------------------------------------- brightness
@njit(cache=True, nogil=True)
def hsv_value_shift(x, c):
    """skimage rgb2hsv -> V = clip(V + c, 0, 1) -> hsv2rgb per pixel, with
    skimage's formulas and branch order; x is uint8 HxWx3, result float64 in [0, 1]."""
    h_, w_, _ = x.shape
    out = np.empty((h_, w_, 3))
    for i in range(h_):
        for j in range(w_):
            r = x[i, j, 0] / 255.0
            g = x[i, j, 1] / 255.0
            b = x[i, j, 2] / 255.0
            v = max(r, g, b)
            delta = v - min(r, g, b)
            if delta == 0.0:
                s = 0.0
                hue = 0.0
            else:
                s = delta / v
                hue = 0.0
                if r == v:
                    hue = (g - b) / delta
                if g == v:
                    hue = 2.0 + (b - r) / delta
                if b == v:
                    hue = 4.0 + (r - g) / delta
                hue = (hue / 6.0) % 1.0
            v = min(max(v + c, 0.0), 1.0)
            hi = math.floor(hue * 6)
            f = hue * 6 - hi
            p = v * (1 - s)
            q = v * (1 - f * s)
            t = v * (1 - (1 - f) * s)
            sector = int(hi) % 6
            if sector == 0:
                rr, gg, bb = v, t, p
            elif sector == 1:
                rr, gg, bb = q, v, p
            elif sector == 2:
                rr, gg, bb = p, v, t
            elif sector == 3:
                rr, gg, bb = p, q, v
            elif sector == 4:
                rr, gg, bb = t, p, v
            else:
                rr, gg, bb = v, p, q
            out[i, j, 0] = rr
            out[i, j, 1] = gg
            out[i, j, 2] = bb
    return out
