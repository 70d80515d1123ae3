"""Camera geometry shared by the models, the trainer and the attacks.

Conventions (docs/ARCHITECTURE.md): depth in metres; K is 3x3 in pixels at the
resolution of the tensor it goes with; a pose ``T_src<-tgt`` maps points in
the target camera frame into the source camera frame. Pixel grids use integer
pixel centres (x = column 0..W-1, y = row 0..H-1), and sampling uses
align_corners=True, which is what that grid means (docs/PROTOCOLS.md §1.4).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

MIN_DEPTH, MAX_DEPTH = 0.1, 100.0


# ----------------------------------------------------------------- depth
def disp_to_depth(disp: torch.Tensor, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH):
    """Sigmoid output -> (scaled inverse depth in [1/max, 1/min], depth in [min, max])."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp
    return scaled, 1.0 / scaled


# ----------------------------------------------------------------- rotations
def rot_from_axisangle(vec: torch.Tensor) -> torch.Tensor:
    """Bx1x3 (or Bx3) axis-angle -> Bx4x4 rotation (Rodrigues, Monodepth2's formula)."""
    vec = vec.reshape(-1, 1, 3)
    angle = torch.norm(vec, 2, 2, True)
    axis = vec / (angle + 1e-7)
    ca, sa = torch.cos(angle), torch.sin(angle)
    c = 1 - ca
    x, y, z = axis[..., 0].unsqueeze(1), axis[..., 1].unsqueeze(1), axis[..., 2].unsqueeze(1)
    xs, ys, zs = x * sa, y * sa, z * sa
    xc, yc, zc = x * c, y * c, z * c
    xyc, yzc, zxc = x * yc, y * zc, z * xc
    rot = torch.zeros((vec.shape[0], 4, 4), dtype=vec.dtype, device=vec.device)
    rot[:, 0, 0] = torch.squeeze(x * xc + ca)
    rot[:, 0, 1] = torch.squeeze(xyc - zs)
    rot[:, 0, 2] = torch.squeeze(zxc + ys)
    rot[:, 1, 0] = torch.squeeze(xyc + zs)
    rot[:, 1, 1] = torch.squeeze(y * yc + ca)
    rot[:, 1, 2] = torch.squeeze(yzc - xs)
    rot[:, 2, 0] = torch.squeeze(zxc - ys)
    rot[:, 2, 1] = torch.squeeze(yzc + xs)
    rot[:, 2, 2] = torch.squeeze(z * zc + ca)
    rot[:, 3, 3] = 1
    return rot


def translation_matrix(t: torch.Tensor) -> torch.Tensor:
    t = t.reshape(-1, 3)
    m = torch.eye(4, dtype=t.dtype, device=t.device).repeat(t.shape[0], 1, 1)
    m[:, :3, 3] = t
    return m


def transformation_from_parameters(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool = False):
    """Monodepth2: M = T(t) R, or with invert the exact inverse R^T T(-t)."""
    rot = rot_from_axisangle(axisangle)
    t = translation.reshape(-1, 3).clone()
    if invert:
        rot = rot.transpose(1, 2)
        t = -t
    trans = translation_matrix(t)
    return torch.matmul(rot, trans) if invert else torch.matmul(trans, rot)


def euler2mat(angle: torch.Tensor) -> torch.Tensor:
    """Bx3 Euler angles (x, y, z) -> Bx3x3, R = Rx Ry Rz (PackNet / MT-SfMLearner)."""
    x, y, z = angle[:, 0], angle[:, 1], angle[:, 2]
    zeros, ones = torch.zeros_like(z), torch.ones_like(z)
    cz, sz = torch.cos(z), torch.sin(z)
    zmat = torch.stack([cz, -sz, zeros, sz, cz, zeros, zeros, zeros, ones], dim=1).view(-1, 3, 3)
    cy, sy = torch.cos(y), torch.sin(y)
    ymat = torch.stack([cy, zeros, sy, zeros, ones, zeros, -sy, zeros, cy], dim=1).view(-1, 3, 3)
    cx, sx = torch.cos(x), torch.sin(x)
    xmat = torch.stack([ones, zeros, zeros, zeros, cx, -sx, zeros, sx, cx], dim=1).view(-1, 3, 3)
    return xmat.bmm(ymat).bmm(zmat)


def pose_vec2mat(vec: torch.Tensor) -> torch.Tensor:
    """Bx6 [t (3), euler (3)] -> Bx4x4 [R | t] (translation first, as in PackNet)."""
    rot = euler2mat(vec[:, 3:])
    out = torch.eye(4, dtype=vec.dtype, device=vec.device).repeat(vec.shape[0], 1, 1)
    out[:, :3, :3] = rot
    out[:, :3, 3] = vec[:, :3]
    return out


# ----------------------------------------------------------------- intrinsics
def intrinsics_from_predictions(focal: torch.Tensor, offset: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """MT-SfMLearner's K: fx = f0 W, fy = f1 W, cx = (o0 + 0.5) H, cy = (o1 + 0.5) H.

    Both principal-point terms use the height: it looks like a bug for cx,
    but it is what the released models were trained with (docs/PROTOCOLS.md §2.8)."""
    f = focal.reshape(-1, 2)
    o = offset.reshape(-1, 2)
    k = torch.zeros((f.shape[0], 3, 3), dtype=f.dtype, device=f.device)
    k[:, 0, 0] = f[:, 0] * width
    k[:, 1, 1] = f[:, 1] * width
    k[:, 0, 2] = (o[:, 0] + 0.5) * height
    k[:, 1, 2] = (o[:, 1] + 0.5) * height
    k[:, 2, 2] = 1.0
    return k


def scale_intrinsics(K: torch.Tensor, sx: float, sy: float) -> torch.Tensor:
    """K for an image resized by (sx, sy): row 0 times sx, row 1 times sy."""
    out = K.clone()
    out[..., 0, :] = out[..., 0, :] * sx
    out[..., 1, :] = out[..., 1, :] * sy
    return out


# ----------------------------------------------------------------- warping
def pixel_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """3 x (H*W) homogeneous integer pixel coordinates (x, y, 1)."""
    ys, xs = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype), torch.arange(width, device=device, dtype=dtype), indexing="ij"
    )
    return torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(height * width, device=device, dtype=dtype)])


def backproject(depth: torch.Tensor, inv_K: torch.Tensor) -> torch.Tensor:
    """Bx1xHxW depth -> Bx4x(H*W) homogeneous camera points X = D K^-1 [x, y, 1]."""
    b, _, h, w = depth.shape
    grid = pixel_grid(h, w, depth.device, depth.dtype)
    rays = torch.matmul(inv_K[:, :3, :3], grid.unsqueeze(0))
    points = depth.reshape(b, 1, -1) * rays
    return torch.cat([points, torch.ones_like(points[:, :1])], dim=1)


def project(points: torch.Tensor, K: torch.Tensor, T: torch.Tensor, height: int, width: int, eps: float = 1e-7):
    """Camera points Bx4xN, pose T_src<-tgt, source K -> sampling grid BxHxWx2
    in [-1, 1] (align_corners=True normalisation), plus source depth Bx1xHxW."""
    b = points.shape[0]
    P = torch.matmul(K[:, :3, :3], T[:, :3, :])
    cam = torch.matmul(P, points)
    z = cam[:, 2:3]
    pix = cam[:, :2] / (z + eps)
    pix = pix.view(b, 2, height, width).permute(0, 2, 3, 1)
    grid = torch.stack([2 * (pix[..., 0] / (width - 1) - 0.5), 2 * (pix[..., 1] / (height - 1) - 0.5)], dim=-1)
    return grid, z.view(b, 1, height, width)


def warp(source: torch.Tensor, depth: torch.Tensor, T: torch.Tensor, K: torch.Tensor, K_source=None, padding="border"):
    """Reconstruct the target view by sampling ``source`` at the projections
    of the target pixels (target depth, pose T_src<-tgt). Returns (image, valid)."""
    b, _, h, w = depth.shape
    K_source = K if K_source is None else K_source
    K4 = _as4(K)
    points = backproject(depth, torch.inverse(K4))
    grid, z = project(points, K_source, T, h, w)
    # grid_sample's CPU kernel reads out of bounds (segfaults) on NaN or huge
    # coordinates, which a point at z ~ 0 or a degenerate learned K produces.
    # Beyond +-2 every coordinate samples the same border (or zero) value with
    # zero gradient, so clamping there changes nothing for those paddings.
    safe = torch.nan_to_num(grid, nan=2.0, posinf=2.0, neginf=-2.0).clamp(-2.0, 2.0)
    image = F.grid_sample(source, safe, mode="bilinear", padding_mode=padding, align_corners=True)
    inside = (grid.abs() <= 1).all(dim=-1, keepdim=True).permute(0, 3, 1, 2) & (z > 0)
    return image, inside


def _as4(K: torch.Tensor) -> torch.Tensor:
    if K.shape[-1] == 4:
        return K
    out = torch.eye(4, dtype=K.dtype, device=K.device).repeat(K.shape[0], 1, 1)
    out[:, :3, :3] = K
    return out
