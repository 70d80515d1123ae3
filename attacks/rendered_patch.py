"""A texture printed on a surface of a rendered view, differentiably in the texture (the patch-3d suite).

A view fixes, per pixel, whether it sees the patch (``mask``), where on the texture (``uv`` in [0, 1]), under what
light (``shade``) and at which mip level (robustbench_sfm/data/target_view.py); this module only looks the texture
up: the mip level is the texture box-filtered 2^level x 2^level (the renderer's pyramid), sampled bilinearly
(grid_sample, align_corners=False: texel centres at (k + 0.5) / size, as the renderer's lookup; clamped at the
border where the renderer tiles, a patch does not repeat), times the shade, clipped to [0, 1] as the renderer clips.
The photometric draws of expectation over transformations act on the printed texture (a gain: the light on it;
a hue rotation about the grey axis: the print's colours) and on the camera's image (a Gaussian blur: focus and
distance; additive Gaussian noise: the sensor).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def mip(texture: torch.Tensor, level: int) -> torch.Tensor:
    """Level ``level`` of the texture's box-filtered pyramid (3 x s/2^level x s/2^level)."""
    k = 2 ** int(level)
    return texture if k == 1 else F.avg_pool2d(texture[None], k)[0]


def hue_rotated(texture: torch.Tensor, angle: float) -> torch.Tensor:
    """The texture's colours rotated by ``angle`` (radians) about the grey axis (greys unchanged)."""
    if angle == 0.0:
        return texture
    k = torch.full((3,), 1.0 / math.sqrt(3.0), dtype=texture.dtype, device=texture.device)
    cross = torch.tensor([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]], dtype=texture.dtype,
                         device=texture.device) / math.sqrt(3.0)  # [k]x of the grey axis k
    c, s = math.cos(angle), math.sin(angle)
    rot = c * torch.eye(3, dtype=texture.dtype, device=texture.device) + s * cross + (1 - c) * torch.outer(k, k)
    return torch.einsum("ij,jhw->ihw", rot, texture)


def printed_on(texture: torch.Tensor, background: torch.Tensor, mask: torch.Tensor, uv: torch.Tensor,
               shade: torch.Tensor, level: list[int], gain: torch.Tensor | None = None,
               hue: torch.Tensor | None = None) -> torch.Tensor:
    """``background`` (B x 3 x H x W) with ``texture`` (3 x s x s) seen where ``mask`` (B x 1 x H x W) is 1:
    looked up at ``uv`` (B x H x W x 2), at each view's mip ``level``, times ``shade`` (B) and ``gain`` (B)."""
    out = []
    for b in range(len(background)):
        tex = hue_rotated(texture, float(hue[b])) if hue is not None else texture
        if gain is not None:
            tex = tex * gain[b]
        grid = (uv[b : b + 1] * 2.0 - 1.0).to(tex.dtype)
        seen = F.grid_sample(mip(tex, level[b])[None], grid, mode="bilinear", padding_mode="border",
                             align_corners=False)[0]
        seen = (seen * shade[b]).clamp(0.0, 1.0)
        out.append(background[b] * (1 - mask[b]) + seen * mask[b])
    return torch.stack(out)


def blurred(images: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Each image under a separable Gaussian blur of its own ``sigma`` (pixels; 0: unchanged)."""
    out = []
    for img, s in zip(images, sigma.tolist(), strict=True):
        if s <= 1e-3:
            out.append(img)
            continue
        r = max(1, math.ceil(3 * s))
        x = torch.arange(-r, r + 1, dtype=img.dtype, device=img.device)
        k = torch.exp(-0.5 * (x / s) ** 2)
        k = k / k.sum()
        c = img.shape[0]
        y = F.conv2d(F.pad(img[None], (r, r, 0, 0), mode="replicate"), k.view(1, 1, 1, -1).repeat(c, 1, 1, 1),
                     groups=c)
        y = F.conv2d(F.pad(y, (0, 0, r, r), mode="replicate"), k.view(1, 1, -1, 1).repeat(c, 1, 1, 1), groups=c)
        out.append(y[0])
    return torch.stack(out)


def sensor_noise(images: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """images + ``noise`` (drawn by the caller: N(0, sigma^2) per pixel, each image its own sigma), clipped."""
    return (images + noise).clamp(0.0, 1.0)
