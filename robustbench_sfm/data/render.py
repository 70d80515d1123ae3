"""Column ray caster for the synthetic world (compiled with numba).

The camera never pitches or rolls and every object is a box with vertical
sides standing on, or floating above, the flat ground. So all rays of an
image column share one horizontal direction: each column needs one 2-D slab
test per box, giving the depth interval where its ray is inside the box's
footprint; each pixel then only compares heights against those intervals
(front face at the entry depth, or the box's top / bottom plane inside the
interval), against the ground plane and the sky. Depth is the exact camera z
of the visible surface (the column's ray parameter), 0 for sky.

Texturing is world-anchored (coordinates on the hit surface, in metres), with
mip-mapped bilinear lookups chosen by the pixel footprint, and Lambertian
shading from one sun direction: appearance does not depend on the viewpoint,
so a scene point looks the same in every frame that sees it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import world as W

SKY_HORIZON = (0.86, 0.90, 0.95)
SKY_ZENITH = (0.42, 0.58, 0.85)
AMBIENT = 0.38
GROUND_SCALE = 4.0  # metres per road-texture tile
MAX_HITS = 96


@njit(cache=True, nogil=True)
def _sample(tex, offsets, sizes, tid, u, v, level, out):
    size = sizes[level]
    base = offsets[tid, level]
    x = u * size - 0.5
    y = v * size - 0.5
    xf, yf = math.floor(x), math.floor(y)
    ax, ay = x - xf, y - yf
    x0, y0 = int(xf) % size, int(yf) % size
    x1, y1 = (x0 + 1) % size, (y0 + 1) % size
    for c in range(3):
        c00 = tex[base + (y0 * size + x0) * 3 + c]
        c01 = tex[base + (y0 * size + x1) * 3 + c]
        c10 = tex[base + (y1 * size + x0) * 3 + c]
        c11 = tex[base + (y1 * size + x1) * 3 + c]
        out[c] = (1 - ay) * ((1 - ax) * c00 + ax * c01) + ay * ((1 - ax) * c10 + ax * c11)


@njit(cache=True, nogil=True)
def _slab(p, d, half):
    """Ray parameters where p + t d enters and leaves [-half, half] (empty: t0 > t1)."""
    if abs(d) < 1e-12:
        return (-1e30, 1e30) if abs(p) <= half else (1e30, -1e30)
    t1, t2 = (-half - p) / d, (half - p) / d
    return min(t1, t2), max(t1, t2)


@njit(cache=True, nogil=True)
def _level(footprint, scale, n_levels, texels):
    x = footprint / scale * texels
    if x <= 1.0:
        return 0
    lv = int(math.floor(math.log2(x) + 0.5))
    return min(lv, n_levels - 1)


@njit(cache=True, nogil=True)
def render_kernel(cam_x, cam_z, cam_h, yaw, fx, fy, cx, cy, height, width, boxes, tex, offsets, sizes, sun,  # noqa: C901
                  ground_tex, texels, out_img, out_depth):
    # one ray per pixel, every branch of the hit test inline: numba compiles it to one loop; split into calls,
    # the same bytes come out slower, so this kernel keeps its complexity (the only one above the threshold)
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    t_in_arr = np.empty(MAX_HITS)
    t_out_arr = np.empty(MAX_HITS)
    box_arr = np.empty(MAX_HITS, dtype=np.int64)
    axis_arr = np.empty(MAX_HITS, dtype=np.int64)
    rgb = np.empty(3)
    n_levels = sizes.shape[0]
    nb = boxes.shape[0]
    for j in range(width):
        u = (j - cx) / fx
        dx = u * cyaw + syaw  # world direction of the column (camera z component = 1)
        dz = -u * syaw + cyaw
        n = 0
        for b in range(nb):
            sa, ca = boxes[b, W.SIN], boxes[b, W.COS]
            rx, rz = cam_x - boxes[b, W.CX], cam_z - boxes[b, W.CZ]
            pa, pb = rx * sa + rz * ca, rx * ca - rz * sa
            da, db = dx * sa + dz * ca, dx * ca - dz * sa
            ha, hb = boxes[b, W.HALF_LEN], boxes[b, W.HALF_WID]
            ta0, ta1 = _slab(pa, da, ha)
            tb0, tb1 = _slab(pb, db, hb)
            t_in, t_out = max(ta0, tb0), min(ta1, tb1)
            if t_out <= t_in or t_in <= 1e-3:
                continue
            # insert, keeping hits sorted by entry depth (the nearest MAX_HITS)
            k = n if n < MAX_HITS else MAX_HITS - 1
            if n == MAX_HITS and t_in >= t_in_arr[k]:
                continue
            while k > 0 and t_in_arr[k - 1] > t_in:
                t_in_arr[k], t_out_arr[k], box_arr[k], axis_arr[k] = (
                    t_in_arr[k - 1], t_out_arr[k - 1], box_arr[k - 1], axis_arr[k - 1])
                k -= 1
            t_in_arr[k], t_out_arr[k], box_arr[k] = t_in, t_out, b
            axis_arr[k] = 0 if ta0 > tb0 else 1
            if n < MAX_HITS:
                n += 1
        for v in range(height):
            yc = (v - cy) / fy
            best, kind, kbest, plane = 1e30, 0, -1, 0.0
            if yc > 1e-9:
                best, kind = cam_h / yc, 1
            for k in range(n):
                t_in = t_in_arr[k]
                if t_in >= best:
                    break
                b = box_arr[k]
                bottom, top = boxes[b, W.BOTTOM], boxes[b, W.TOP]
                hh = cam_h - yc * t_in
                if bottom <= hh <= top:
                    best, kind, kbest = t_in, 2, k
                    break
                if cam_h > top and yc > 1e-9:
                    tc = (cam_h - top) / yc
                    if t_in <= tc <= t_out_arr[k] and tc < best:
                        best, kind, kbest, plane = tc, 3, k, top
                elif cam_h < bottom and yc < -1e-9:
                    tc = (cam_h - bottom) / yc
                    if t_in <= tc <= t_out_arr[k] and tc < best:
                        best, kind, kbest, plane = tc, 3, k, bottom
            if kind == 0:
                elev = math.atan(-yc)
                a = min(max(elev / 0.6, 0.0), 1.0)
                for c in range(3):
                    out_img[v, j, c] = SKY_HORIZON[c] * (1 - a) + SKY_ZENITH[c] * a
                out_depth[v, j] = 0.0
                continue
            t = best
            px, pz = cam_x + t * dx, cam_z + t * dz
            tint_r = tint_g = tint_b = 1.0
            if kind == 1:  # ground: world-anchored road texture
                nx, ny, nz = 0.0, -1.0, 0.0
                um, vm, tid, scale = px, pz, ground_tex, GROUND_SCALE
                foot = max(t / fx, t * t / (fy * cam_h))
            else:
                b = box_arr[kbest]
                sa, ca = boxes[b, W.SIN], boxes[b, W.COS]
                qx, qz = px - boxes[b, W.CX], pz - boxes[b, W.CZ]
                la, lb = qx * sa + qz * ca, qx * ca - qz * sa
                tint_r, tint_g, tint_b = boxes[b, W.TINT_R], boxes[b, W.TINT_G], boxes[b, W.TINT_B]
                if kind == 2:  # a vertical face
                    if axis_arr[kbest] == 0:
                        sgn = -1.0 if dx * sa + dz * ca > 0 else 1.0
                        nx, ny, nz = sgn * sa, 0.0, sgn * ca
                        um = lb + boxes[b, W.HALF_WID]
                    else:
                        sgn = -1.0 if dx * ca - dz * sa > 0 else 1.0
                        nx, ny, nz = sgn * ca, 0.0, -sgn * sa
                        um = la + boxes[b, W.HALF_LEN]
                    vm = cam_h - yc * t
                    tid, scale = int(boxes[b, W.TEX_SIDE]), boxes[b, W.SCALE_SIDE]
                    norm = math.sqrt(dx * dx + dz * dz + yc * yc)
                    facing = abs(dx * nx + dz * nz) / norm
                    foot = t / fx / max(facing, 0.25)
                else:  # top or bottom of a box
                    nx, ny, nz = 0.0, (-1.0 if plane < cam_h else 1.0), 0.0
                    um, vm = la, lb
                    tid, scale = int(boxes[b, W.TEX_CAP]), boxes[b, W.SCALE_CAP]
                    foot = max(t / fx, t * t / (fy * max(abs(cam_h - plane), 0.05)))
            _sample(tex, offsets, sizes, tid, um / scale, vm / scale, _level(foot, scale, n_levels, texels), rgb)
            shade = AMBIENT + (1.0 - AMBIENT) * max(0.0, nx * sun[0] + ny * sun[1] + nz * sun[2])
            out_img[v, j, 0] = rgb[0] * tint_r * shade
            out_img[v, j, 1] = rgb[1] * tint_g * shade
            out_img[v, j, 2] = rgb[2] * tint_b * shade
            out_depth[v, j] = t


def render_frame(world: W.World, pose: np.ndarray, s_cam: float, K: np.ndarray, height: int, width: int,
                 texture_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(HxWx3 uint8 image, HxW float32 depth with 0 = sky) of the camera with
    camera-to-world ``pose`` (yaw only), arclength ``s_cam``, intrinsics K (pixels)."""
    return render_boxes(world.visible_boxes(s_cam), world.sun, pose, K, height, width, texture_seed)


def render_boxes(boxes: np.ndarray, sun: np.ndarray, pose: np.ndarray, K: np.ndarray, height: int, width: int,
                 texture_seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """`render_frame` of an explicit box table (a street's visible boxes, and objects placed into it:
    data/targets.py) under the sun direction ``sun``."""
    tex, offsets, sizes = W.texture_bank(texture_seed)
    boxes = np.ascontiguousarray(boxes, dtype=np.float64)
    yaw = math.atan2(pose[0, 2], pose[2, 2])
    img = np.empty((height, width, 3), dtype=np.float32)
    depth = np.empty((height, width), dtype=np.float32)
    render_kernel(float(pose[0, 3]), float(pose[2, 3]), float(-pose[1, 3]), yaw, float(K[0, 0]), float(K[1, 1]),
                  float(K[0, 2]), float(K[1, 2]), height, width, boxes, tex, offsets, sizes, sun,
                  W.TEX["road"], float(W.TEXTURE_SIZE), img, depth)
    return np.round(np.clip(img, 0.0, 1.0) * 255.0).astype(np.uint8), depth
