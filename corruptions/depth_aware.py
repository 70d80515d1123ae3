"""Depth-aware corruptions, after 3D Common Corruptions (Kar et al., CVPR
2022; docs/CORRUPTIONS-3D.md §1), re-implemented from its description: the
image and a dense depth map in metres go in, so fog thickens with distance,
a focus plane blurs what is nearer or farther, and motion blur grows with
parallax.

    from corruptions.depth_aware import corrupt_depth_aware
    out = corrupt_depth_aware(image_uint8, depth_metres, "fog_3d", severity=5)

- ``fog_3d``: transmittance t = exp(-alpha * d_hat), 3DCC's alpha per
  severity, airlight A = the image's mean. d_hat needs a metric normaliser:
  3DCC's unit (Taskonomy depth / 8000, about 15.6 m, clipped below 1) maps an
  indoor room onto [0, 1); ``FOG_NORMALISER`` maps a driving scene the same
  way, d_hat = min(d, 80 m) / 80 m (80 m: the KITTI / Eigen evaluation cap),
  so severity 1 is a haze a car sees through and severity 5 hides what is
  beyond ~20 m. With 3DCC's own unit every KITTI scene would be white fog at
  every severity.
- ``near_focus`` / ``far_focus``: the depth-quantile defocus stack (9
  quantiles, focus on the nearest / the 87.5th percentile, aperture
  severity + 2 / severity + 0.5, Gaussian sigma r_k = a |q_k - f| / q_k px,
  kernel int(3 r_k) made odd, replicate border, blending weights 1 - dl^2).
  Scale-free: no normaliser.
- ``xy_motion_blur_layered`` / ``z_motion_blur_layered``: **approximations**
  of 3DCC's xy / z motion blur, which re-projects a point cloud along a
  camera path with CUDA kernels and fills disocclusions with an inpainting
  network. Here the nearest point moves along 3DCC's path (xy: a pixel shift
  (u, v), u in [50, 75) px of a random sign, v in [-75, 75), for the first N
  of 60 steps, N = 20..60; z: a forward move to 1 / (1 - 0.45 t) magnification
  about the image centre, N = 20..38, deterministic), scaled from 3DCC's 512
  px to the image width; a depth layer moves by that times q_min / q_k
  (parallax, blur length proportional to 1 / depth), averaged over the
  path, and layers are blended as in the defocus stack. No disocclusion
  filling, no occlusion between layers.

Every function here is harness-free: numpy + OpenCV, uint8 HxWx3 and HxW
metres in, uint8 out (values truncated as the 2D ones), randomness only
through the explicit generator (xy's direction).
"""
from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np

from ._rng import RngLike, as_rng, integers
from .checks import check_image, check_severity
from .names import COUNTERPART, DEPTH_NAMES  # noqa: F401 - also read from here

RANDOM_3D = frozenset({"xy_motion_blur_layered"})
FOG_METRES_PER_UNIT = 80.0
FOG_NORMALISER = "range80-v1"  # d_hat = min(d, 80 m) / 80 m; a new choice gets a new name
N_QUANTILES = 8  # 9 quantile layers, 0, 1/8, ..., 1
PATH_STEPS = 60  # 3DCC's camera path
SOURCE_WIDTH = 512.0  # 3DCC's images; pixel shifts scale with the width
STEP_PX = 2.0  # the nearest layer's path is sampled every 2 px (xy) ...
ZOOM_STEP_PX = 4.0  # ... and every 4 px at the image border (z; imagecorruptions' zoom_blur: ~3 px)

PARAMS_3D: dict[str, list] = {
    "fog_3d": [4, 8, 12, 16, 20],  # alpha per normalised depth unit
    "near_focus": [3, 4, 5, 6, 7],  # aperture (focus: the nearest quantile)
    "far_focus": [1.5, 2.5, 3.5, 4.5, 5.5],  # aperture (focus: the 87.5th percentile)
    "xy_motion_blur_layered": [20, 30, 40, 50, 60],  # path steps averaged, of 60
    "z_motion_blur_layered": [20, 25, 30, 35, 38],
    "z_forward": [0.45],  # forward move at t = 1, in units of the nearest depth (3DCC's crop 0.5-0.6)
}


def params_hash_3d() -> str:
    blob = json.dumps({"params": PARAMS_3D, "fog_normaliser": FOG_NORMALISER}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


# ----------------------------------------------------------------- checks
def check_depth(depth, image: np.ndarray) -> np.ndarray:
    if not isinstance(depth, np.ndarray):
        raise ValueError(f"depth: expected a numpy.ndarray (HxW metres), got {type(depth).__name__}")
    if depth.ndim != 2 or depth.shape != image.shape[:2]:
        raise ValueError(f"depth: expected shape {image.shape[:2]} (the image's HxW), got {depth.shape}")
    d = depth.astype(np.float64)
    bad = ~np.isfinite(d) | (d <= 0)
    if bad.any():
        raise ValueError(f"depth: must be dense, finite and > 0 (metres); {int(bad.sum())} pixels are not "
                         "(densify sparse LiDAR first)")
    return d


# ----------------------------------------------------------------- fog
def fog_transmittance(depth: np.ndarray, severity: int) -> np.ndarray:
    alpha = PARAMS_3D["fog_3d"][severity - 1]
    return np.exp(-alpha * np.minimum(depth, FOG_METRES_PER_UNIT) / FOG_METRES_PER_UNIT)


def fog_3d(x: np.ndarray, depth: np.ndarray, severity: int, _rng=None) -> np.ndarray:
    img = x / 255.0
    t = fog_transmittance(depth, severity)[..., None]
    return (t * img + img.mean() * (1.0 - t)) * 255


# ----------------------------------------------------------------- the layer stack
def quantiles(depth: np.ndarray) -> np.ndarray:
    q = np.quantile(depth, np.linspace(0.0, 1.0, N_QUANTILES + 1))  # linear, as torch.quantile
    q[0] -= 1e-4
    q[-1] += 1e-4
    return q


def membership(depth: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k, weight of layer k, weight of layer k+1) per pixel: depth between q_k
    and q_k+1, dl = its place between them, weights 1 - dl^2 and 1 - (1-dl)^2, normalised."""
    k = np.clip(np.searchsorted(q, depth, side="right") - 1, 0, len(q) - 2)
    dl = (depth - q[k]) / (q[k + 1] - q[k])
    wl, wr = 1.0 - dl**2, 1.0 - (1.0 - dl) ** 2
    total = wl + wr
    return k, wl / total, wr / total


def composite(layer, depth: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Blend per-layer images (``layer(k)``: the image of quantile layer k,
    computed only for layers some pixel reads) by each pixel's membership."""
    k, wl, wr = membership(depth, q)
    wl, wr = wl.astype(np.float32), wr.astype(np.float32)
    out = None
    for j in range(len(q)):
        weight = np.where(k == j, wl, np.float32(0.0))
        weight += np.where(k + 1 == j, wr, np.float32(0.0))
        if not weight.any():
            continue
        img = layer(j)
        if out is None:
            out = np.zeros(img.shape, dtype=np.float32)
        out += img * weight[..., None]
    return out


# ----------------------------------------------------------------- focus
def focus_radii(depth: np.ndarray, severity: int, which: str) -> tuple[np.ndarray, float, np.ndarray]:
    """(quantiles q_k, focus distance f, blur radius r_k = a |q_k - f| / q_k in px)."""
    q = quantiles(depth)
    f = float(q[0] if which == "near_focus" else q[N_QUANTILES - 1])
    a = PARAMS_3D[which][severity - 1]
    return q, f, a * np.abs(q - f) / q


LARGE_SIGMA = 16.0  # px: wider blurs run on a downsampled copy (see gaussian_layer)


def _gaussian(img: np.ndarray, r: float) -> np.ndarray:
    k = int(3 * r)
    k += 1 - k % 2  # odd: truncated near +-1.5 sigma, as 3DCC's kernel
    return cv2.GaussianBlur(img, (k, k), sigmaX=float(r), sigmaY=float(r), borderType=cv2.BORDER_REPLICATE)


def gaussian_layer(img: np.ndarray, r: float) -> np.ndarray:
    """Gaussian blur of sigma r px (none below 0.1 px). Above LARGE_SIGMA the
    blur is computed at 1/f resolution (f = r / 16: still 16 px of sigma
    there) and resized back: a far-focus near layer can need sigma ~ 100 px,
    whose full kernel costs 20 ms. Measured at 640x192: 0.18 grey levels mean
    difference at sigma 30 (tests/test_corruptions_kitti_c_3d.py), 3 at sigma
    100, where the kernel is wider than the image and the border dominates."""
    if r < 0.1:
        return img
    if r <= LARGE_SIGMA:
        return _gaussian(img, r)
    h, w = img.shape[:2]
    f = r / 16.0
    small = cv2.resize(img, (max(1, round(w / f)), max(1, round(h / f))), interpolation=cv2.INTER_AREA)
    blurred = _gaussian(small, r * small.shape[1] / w)
    return cv2.resize(blurred, (w, h), interpolation=cv2.INTER_LINEAR)


def focus(x: np.ndarray, depth: np.ndarray, severity: int, which: str) -> np.ndarray:
    q, _, r = focus_radii(depth, severity, which)
    img = (x / 255.0).astype(np.float32)
    return composite(lambda k: gaussian_layer(img, float(r[k])), depth, q) * 255


def near_focus(x, depth, severity, _rng=None):
    return focus(x, depth, severity, "near_focus")


def far_focus(x, depth, severity, _rng=None):
    return focus(x, depth, severity, "far_focus")


# ----------------------------------------------------------------- motion (layered approximation)
def parallax(q: np.ndarray) -> np.ndarray:
    """How far each layer moves relative to the nearest point: q_min / q_k (blur length proportional to 1 / depth)."""
    return (q[0] + 1e-4) / q


def xy_shift(width: int, severity: int, rng) -> np.ndarray:
    """The nearest point's shift over the averaged part of the path, in px of this width."""
    u = int(integers(rng, 50, 75)) * (1 if int(integers(rng, 0, 2)) else -1)
    v = int(integers(rng, -75, 75))
    steps = PARAMS_3D["xy_motion_blur_layered"][severity - 1]
    return np.array([u, v], dtype=np.float64) * (steps / PATH_STEPS) * (width / SOURCE_WIDTH)


def path_layers(img: np.ndarray, warps: list[np.ndarray], needed: np.ndarray) -> dict[int, np.ndarray]:
    """Each layer's image: the mean of the first needed[k] + 1 frames along the
    path (frame j: ``img`` warped by warps[j]), in one pass over the frames."""
    h, w = img.shape[:2]
    acc = np.zeros_like(img, dtype=np.float32)
    snapshots: dict[int, np.ndarray] = {}
    wanted = set(needed.tolist())
    for j in range(int(needed.max()) + 1):
        if j == 0:
            acc += img
        else:
            acc += cv2.warpAffine(img, warps[j], (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if j in wanted:
            snapshots[j] = acc / (j + 1)
    return {k: snapshots[int(n)] for k, n in enumerate(needed)}


def motion_lengths(depth: np.ndarray, severity: int, which: str, width: int, rng=None) -> np.ndarray:
    """Each quantile layer's blur length in px (at the image border for z):
    the nearest point's, times its parallax q_min / q_k."""
    q = quantiles(depth)
    if which == "xy_motion_blur_layered":
        nearest = float(np.hypot(*xy_shift(width, severity, as_rng(rng))))
    else:
        nearest = z_zoom(severity) * width / 2
    return nearest * parallax(q)


def z_zoom(severity: int) -> float:
    """The nearest point's magnification - 1 at the end of the averaged path."""
    t = PARAMS_3D["z_motion_blur_layered"][severity - 1] / PATH_STEPS
    return 1.0 / (1.0 - PARAMS_3D["z_forward"][0] * t) - 1.0


def xy_motion_blur_layered(x: np.ndarray, depth: np.ndarray, severity: int, rng) -> np.ndarray:
    img = (x / 255.0).astype(np.float32)
    q = quantiles(depth)
    shift = xy_shift(img.shape[1], severity, rng)
    frames = max(1, int(np.ceil(np.hypot(*shift) / STEP_PX)))
    warps = [np.array([[1, 0, shift[0] * j / frames], [0, 1, shift[1] * j / frames]], dtype=np.float64)
             for j in range(frames + 1)]
    needed = np.rint(frames * parallax(q)).astype(int)
    layers = path_layers(img, warps, needed)
    return composite(layers.__getitem__, depth, q) * 255


def z_motion_blur_layered(x: np.ndarray, depth: np.ndarray, severity: int, _rng=None) -> np.ndarray:
    img = (x / 255.0).astype(np.float32)
    h, w = img.shape[:2]
    q = quantiles(depth)
    zoom = z_zoom(severity)
    frames = max(1, int(np.ceil(zoom * max(h, w) / 2 / ZOOM_STEP_PX)))
    centre = (w / 2 - 0.5, h / 2 - 0.5)
    warps = [cv2.getRotationMatrix2D(centre, 0.0, 1.0 + zoom * j / frames) for j in range(frames + 1)]
    needed = np.rint(frames * parallax(q)).astype(int)
    layers = path_layers(img, warps, needed)
    return composite(layers.__getitem__, depth, q) * 255


_FUNCS = {"fog_3d": fog_3d, "near_focus": near_focus, "far_focus": far_focus,
          "xy_motion_blur_layered": xy_motion_blur_layered, "z_motion_blur_layered": z_motion_blur_layered}
assert tuple(_FUNCS) == DEPTH_NAMES


def corrupt_depth_aware(image: np.ndarray, depth: np.ndarray, name: str, severity: int = 5,
                        rng: RngLike = None) -> np.ndarray:
    """Corrupt a uint8 HxWx3 RGB image with its dense HxW depth in metres; uint8 out."""
    image = check_image(image)
    if name not in _FUNCS:
        raise ValueError(f"name: unknown depth-aware corruption {name!r}. Allowed: {', '.join(DEPTH_NAMES)}")
    severity = check_severity(severity)
    d = check_depth(depth, image)
    out = _FUNCS[name](image, d, severity, as_rng(rng))
    # truncation as 3DCC's ToPILImage; +1e-3 keeps float32 round-off (127.99998) from dropping a level
    return np.clip(np.asarray(out, dtype=np.float64) + 1e-3, 0, 255).astype(np.uint8)
