"""A view of a street with an object placed into it (targets.py): the ray caster's image and exact depth, and for
each pixel whether it sees the object's patch, where on the texture, under what light; and the target region.

The ray caster (render.py) renders the street with the object's boxes added (their own textures: the benign scene
the patch is then printed on). Each pixel's surface point is back-projected from its exact depth (camera z along the
pixel's ray, the kernel's convention: pixel j's ray through x = (j - cx) / fx); a pixel sees the patch where that
point lies on the patch's rectangle (within 1 mm + 0.01 % of the depth), so whatever stands in front of it (a parked
car, a pole) occludes it exactly as the renderer does. Texture coordinates (u, v) in [0, 1] are the point's
position on the rectangle; the shading is the renderer's Lambertian term for the patch's normal (AMBIENT + (1 -
AMBIENT) max(0, n . sun)); the mip level is chosen, as the renderer chooses its own, from the pixel footprint
(depth / fx over the cosine of the viewing angle, floored at 0.25 for a wall, and the renderer's ground formula for
a road patch), one level per view: the median over the patch's pixels. Every quantity is fixed for a view, so the
patched image is differentiable in the texture (attacks/rendered_patch.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import render
from . import world as W
from .targets import Placed


@dataclass
class TargetView:
    image: np.ndarray  # HxWx3 uint8: the street with the object in its own textures
    depth: np.ndarray  # HxW float32 metres, 0 = sky: the exact depth of the patched scene
    patch: np.ndarray  # HxW bool: the pixels that see the patch
    uv: np.ndarray  # HxWx2 float32 in [0, 1]: texture coordinates (u along columns, v down rows) where patch
    shade: float
    footprint: float  # metres of the patch's surface per pixel (median over its pixels; nan where none)
    region: np.ndarray  # HxW bool: the target region (the car; else the patch itself)
    distance: float  # camera z of the patch's centre, m
    gt_in_region: bool = True  # whether `depth` is the patched scene's inside the region (a pasted billboard: no)


def surface_points(depth: np.ndarray, pose: np.ndarray, K: np.ndarray) -> np.ndarray:
    """HxWx3 world points of every pixel's visible surface (the ray caster's rays; sky pixels at the camera)."""
    h, w = depth.shape
    j, i = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = depth.astype(np.float64)
    cam = np.stack([(j - K[0, 2]) / K[0, 0] * z, (i - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    return cam @ pose[:3, :3].T + pose[:3, 3]


def in_boxes(points: np.ndarray, boxes: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Which points lie in (or on, within ``tol``) any of the boxes."""
    out = np.zeros(points.shape[:-1], dtype=bool)
    for row in boxes:
        qx, qz = points[..., 0] - row[W.CX], points[..., 2] - row[W.CZ]
        la = qx * row[W.SIN] + qz * row[W.COS]
        lb = qx * row[W.COS] - qz * row[W.SIN]
        height = -points[..., 1]
        out |= ((np.abs(la) <= row[W.HALF_LEN] + tol) & (np.abs(lb) <= row[W.HALF_WID] + tol)
                & (height >= row[W.BOTTOM] - tol) & (height <= row[W.TOP] + tol))
    return out


def render_view(street: W.World, placed: Placed, pose: np.ndarray, s_cam: float, K: np.ndarray, height: int,
                width: int, texture_seed: int = 0) -> TargetView:
    boxes = np.concatenate([street.visible_boxes(s_cam), placed.boxes]) if len(placed.boxes) else \
        street.visible_boxes(s_cam)
    image, depth = render.render_boxes(boxes, street.sun, pose, K, height, width, texture_seed)
    points = surface_points(depth, pose, K)
    seen = depth > 0
    tol = 1e-3 + 1e-4 * depth.astype(np.float64)
    q = points - placed.origin
    su, sv, sn = q @ placed.axis_u, q @ placed.axis_v, q @ placed.normal
    w_p, h_p = placed.size
    patch = seen & (np.abs(sn) <= tol) & (su >= 0) & (su <= w_p) & (sv >= 0) & (sv <= h_p)
    if placed.disc:
        patch &= ((su / w_p - 0.5) ** 2 + (sv / h_p - 0.5) ** 2) <= 0.25
    uv = np.stack([su / w_p, sv / h_p], axis=-1).clip(0.0, 1.0).astype(np.float32)
    shade = render.AMBIENT + (1.0 - render.AMBIENT) * max(0.0, float(placed.normal @ street.sun))
    region = seen & in_boxes(points, placed.boxes[: placed.region_boxes], tol) if placed.region_boxes else patch
    centre = placed.origin + placed.axis_u * w_p / 2 + placed.axis_v * h_p / 2
    distance = float((np.linalg.inv(pose) @ np.append(centre, 1.0))[2])
    return TargetView(image, depth, patch, uv, shade, footprint_of(depth, patch, pose, K, placed), region, distance)


def footprint_of(depth, patch, pose, K, placed: Placed) -> float:
    """The median pixel footprint (m) over the patch's pixels (``depth``: their camera z), by the renderer's rule."""
    if not patch.any():
        return float("nan")
    i, j = np.nonzero(patch)
    t = depth[i, j].astype(np.float64)
    rays = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(t)], axis=-1) @ pose[:3, :3].T
    if placed.normal[1] < -0.5:  # on the road: the renderer's ground footprint
        cam_h = max(abs(float((pose[:3, 3] - placed.origin) @ placed.normal)), 0.05)  # the camera above the plane
        foot = np.maximum(t / K[0, 0], t * t / (K[1, 1] * cam_h))
    else:
        facing = np.abs(rays @ placed.normal) / np.linalg.norm(rays, axis=-1)
        foot = t / K[0, 0] / np.maximum(facing, 0.25)
    return float(np.median(foot))


def mip_level(footprint: float, size: tuple[float, float], texels: int) -> int:
    """The texture's mip level for a view (the renderer's rule): texels per pixel, rounded in log2."""
    if not math.isfinite(footprint):
        return 0
    x = footprint * texels / min(size)
    if x <= 1.0:
        return 0
    return min(int(math.floor(math.log2(x) + 0.5)), int(math.log2(texels)))
