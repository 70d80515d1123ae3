"""The appearance-based self-supervised loss (Monodepth2 / MT-SfMLearner),
shared by the trainer and by the PGD attack of the benchmark.

Per scale: every disparity is upsampled to the input resolution (or, with
``scales_at='native'``, the images and K are resized to it), turned into
depth, and each neighbour is warped into the target view with the predicted
(or given) pose and K. The photometric error is 0.85 (1 - SSIM) / 2 + 0.15 L1,
averaged over channels; the per-pixel minimum over the neighbours' errors,
and (auto-masking) over the unwarped neighbours' errors, is averaged over the
image. Edge-aware smoothness of the mean-normalised native-scale disparity,
weighted 1e-3 / 2^scale, is added; the loss is the mean over scales.
Everything is per sample (shape B), so attacks can treat samples independently.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from . import geometry

SSIM_C1, SSIM_C2 = 0.01**2, 0.03**2


def _box3(x: torch.Tensor) -> torch.Tensor:
    """3x3 mean of an already padded map (= avg_pool2d(3, stride 1), separably,
    several times faster than the pooling kernel on CPU, with cheap gradients)."""
    s = x[..., :, :-2] + x[..., :, 1:-1] + x[..., :, 2:]
    return (s[..., :-2, :] + s[..., 1:-1, :] + s[..., 2:, :]) / 9.0


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """The SSIM *loss* clamp((1 - SSIM) / 2, 0, 1) per pixel and channel, with
    reflection padding and 3x3 means (Monodepth2's SSIM module)."""
    c = x.shape[1]
    stats = _box3(F.pad(torch.cat([x, y, x * x, y * y, x * y], 1), (1, 1, 1, 1), mode="reflect"))
    mu_x, mu_y, xx, yy, xy = stats.split(c, dim=1)
    sigma_x, sigma_y, sigma_xy = xx - mu_x**2, yy - mu_y**2, xy - mu_x * mu_y
    num = (2 * mu_x * mu_y + SSIM_C1) * (2 * sigma_xy + SSIM_C2)
    den = (mu_x**2 + mu_y**2 + SSIM_C1) * (sigma_x + sigma_y + SSIM_C2)
    return torch.clamp((1 - num / den) / 2, 0, 1)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """Bx1xHxW: alpha * SSIM loss + (1 - alpha) * L1, each averaged over channels."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return alpha * ssim(pred, target).mean(1, keepdim=True) + (1 - alpha) * l1


def smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Per-sample edge-aware smoothness of mean-normalised disparity: the mean
    of |dx d| e^(-|dx I|) plus the mean of |dy d| e^(-|dy I|)."""
    disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    gdx = (disp[..., :, :-1] - disp[..., :, 1:]).abs()
    gdy = (disp[..., :-1, :] - disp[..., 1:, :]).abs()
    gix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    giy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (gdx * torch.exp(-gix)).mean(dim=(1, 2, 3)) + (gdy * torch.exp(-giy)).mean(dim=(1, 2, 3))


@dataclass(frozen=True)
class LossConfig:
    automask: bool = True
    smoothness_weight: float = 1e-3
    upsample: str = "bilinear"  # Monodepth2: bilinear (align_corners=False); MT-SfMLearner: nearest
    #: 'full': every scale's disparity is upsampled to the input size (both papers);
    #: 'native': each scale is scored at its own size with resized images and K
    #: (Monodepth2's v1_multiscale ablation; ~3x cheaper, used by the CPU demo)
    scales_at: str = "full"
    ssim_alpha: float = 0.85
    padding: str = "border"


def appearance_loss(
    target: torch.Tensor,
    sources: Mapping[int, torch.Tensor],
    disps: Sequence[torch.Tensor] | None,
    poses: Mapping[int, torch.Tensor],
    K: torch.Tensor,
    *,
    depths: Sequence[torch.Tensor] | None = None,
    config: LossConfig = LossConfig(),
    identity_noise: torch.Generator | None = None,
) -> tuple[torch.Tensor, dict]:
    """Per-sample loss (B,) and a dict of diagnostics.

    target Bx3xHxW; sources {offset: Bx3xHxW}; disps: sigmoid disparities at
    scales 0..n-1; poses {offset: Bx4x4 T_src<-tgt}; K Bx3x3 at HxW.
    depths: metric depth maps instead of disps, for models that only answer
    depth (their inverse depth serves the smoothness term).
    identity_noise: a generator for Monodepth2's 1e-5 tie-break noise on the
    identity errors (None: no noise, as MT-SfMLearner, and deterministic).
    Neighbours missing from ``sources`` are simply not used (a sequence's
    first or last frame uses the one feasible pair).
    """
    if not sources:
        raise ValueError("appearance_loss needs at least one neighbouring frame")
    if (disps is None) == (depths is None):
        raise ValueError("appearance_loss needs exactly one of disps or depths")
    maps = disps if disps is not None else [1.0 / d.clamp(min=1e-3) for d in depths]
    h, w = target.shape[-2:]
    offsets = sorted(sources)
    identity = None
    if config.automask:
        identity = torch.cat([photometric_error(sources[o], target, config.ssim_alpha) for o in offsets], 1)
        if identity_noise is not None:
            noise = torch.randn(identity.shape, generator=identity_noise, dtype=identity.dtype)
            identity = identity + noise.to(identity.device) * 1e-5
    total = torch.zeros(target.shape[0], dtype=target.dtype, device=target.device)
    auto_share = None
    for s, disp in enumerate(maps):
        tgt, srcs, Ks, ident = target, sources, K, identity
        if config.scales_at == "native" and disp.shape[-2:] != (h, w):
            size = disp.shape[-2:]
            def down(x, size=size):
                return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
            tgt, srcs = down(target), {o: down(sources[o]) for o in offsets}
            Ks = geometry.scale_intrinsics(K, size[1] / w, size[0] / h)
            ident = None if identity is None else torch.cat(
                [photometric_error(srcs[o], tgt, config.ssim_alpha) for o in offsets], 1)
            up = disp
        elif config.upsample == "nearest":
            up = F.interpolate(disp, size=(h, w), mode="nearest")
        else:
            up = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False)
        if depths is not None:  # the metric map at this scale, resized the same way
            depth = 1.0 / up.clamp(min=1e-6)
        else:
            depth = geometry.disp_to_depth(up)[1]
        reproj = torch.cat([
            photometric_error(geometry.warp(srcs[o], depth, poses[o], Ks, padding=config.padding)[0], tgt,
                              config.ssim_alpha)
            for o in offsets
        ], 1)
        combined = torch.cat([ident, reproj], 1) if ident is not None else reproj
        best, idx = combined.min(dim=1)
        loss = best.mean(dim=(1, 2))
        if ident is not None and s == 0:
            auto_share = (idx < ident.shape[1]).float().mean().item()
        if config.smoothness_weight:
            image_s = target if disp.shape[-2:] == (h, w) else F.interpolate(
                target, size=disp.shape[-2:], mode="bilinear", align_corners=False, antialias=True)
            loss = loss + config.smoothness_weight / (2**s) * smoothness(disp, image_s)
        total = total + loss
    return total / len(maps), {"automasked_fraction": auto_share}
