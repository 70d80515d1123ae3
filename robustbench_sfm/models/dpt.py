"""DPT-style pieces of MT-SfMLearner: reassemble modules (tokens -> maps)
and the depth decoder (scratch convs, fusion blocks with BatchNorm, heads),
with MT-SfMLearner's state-dict layout (docs/PROTOCOLS.md §2.3-2.4)."""
from __future__ import annotations

import torch.nn.functional as F
from torch import nn


class Transpose(nn.Module):
    def forward(self, tokens):
        return tokens.transpose(1, 2)


class Unflatten(nn.Module):
    """B x C x N -> B x C x h x w, with the grid given at call time."""

    def forward(self, x, grid):
        return x.unflatten(2, grid)


class Interpolate(nn.Module):
    def __init__(self, scale_factor: float, mode: str = "bilinear", align_corners: bool = True):
        super().__init__()
        self.scale_factor, self.mode, self.align_corners = scale_factor, mode, align_corners

    def forward(self, x):
        return F.interpolate(x, scale_factor=self.scale_factor, mode=self.mode, align_corners=self.align_corners)


class Reassemble(nn.Sequential):
    """[0] transpose tokens, [1] unflatten to the patch grid, [2] 1x1 conv,
    [3] optional resample: the indices of MT-SfMLearner's checkpoints."""

    def __init__(self, dim: int, channels: int, resample: nn.Module | None):
        mods = [Transpose(), Unflatten(), nn.Conv2d(dim, channels, 1)]
        if resample is not None:
            mods.append(resample)
        super().__init__(*mods)

    def forward(self, tokens, grid):
        x = self[1](self[0](tokens), grid)
        for m in list(self)[2:]:
            x = m(x)
        return x


def depth_reassembles(dim: int, channels) -> nn.ModuleList:
    """Depth encoder: transposed convs k = s = 2^(L-i-2) (none when 1) for
    i < L-1, a 3x3 stride-2 conv for the last module."""
    n = len(channels)
    mods = []
    for i, c in enumerate(channels):
        if i == n - 1:
            resample = nn.Conv2d(c, c, 3, stride=2, padding=1)
        else:
            k = 2 ** (n - i - 2)
            resample = nn.ConvTranspose2d(c, c, k, stride=k) if k > 1 else None
        mods.append(Reassemble(dim, c, resample))
    return nn.ModuleList(mods)


def pose_reassembles(dim: int, channels=(64, 256, 512, 1024, 2048)) -> nn.ModuleList:
    """Pose encoder: transposed convs k = s = 8, 4, 2, 1 (the k = 1 one is
    kept: it is in the checkpoints), then a 1x1 conv + bilinear x0.5."""
    mods = [Reassemble(dim, c, nn.ConvTranspose2d(c, c, k, stride=k))
            for c, k in zip(channels[:4], (8, 4, 2, 1), strict=True)]
    mods.append(Reassemble(dim, channels[4], Interpolate(0.5)))
    return nn.ModuleList(mods)


class ResidualConvUnit(nn.Module):
    """ReLU -> 3x3 conv -> BN -> ReLU -> 3x3 conv -> BN, plus the input."""

    def __init__(self, features: int):
        super().__init__()
        self.conv1 = nn.Conv2d(features, features, 3, 1, 1, bias=False)
        self.conv2 = nn.Conv2d(features, features, 3, 1, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(features)
        self.bn2 = nn.BatchNorm2d(features)
        self.activation = nn.ReLU(False)

    def forward(self, x):
        out = self.bn1(self.conv1(self.activation(x)))
        out = self.bn2(self.conv2(self.activation(out)))
        return out + x


class FeatureFusionBlock(nn.Module):
    """out = x0 (+ RCU1(x1)); RCU2; bilinear x2 (align_corners=True); 1x1 out_conv."""

    def __init__(self, features: int):
        super().__init__()
        self.out_conv = nn.Conv2d(features, features, 1, bias=True)
        self.resConfUnit1 = ResidualConvUnit(features)
        self.resConfUnit2 = ResidualConvUnit(features)

    def forward(self, *xs):
        out = xs[0]
        if len(xs) == 2:
            out = out + self.resConfUnit1(xs[1])
        out = self.resConfUnit2(out)
        out = F.interpolate(out, scale_factor=2, mode="bilinear", align_corners=True)
        return self.out_conv(out)


class Scratch(nn.Module):
    def __init__(self, in_channels, features: int):
        super().__init__()
        self.layers_rn = nn.ModuleList([nn.Conv2d(c, features, 3, 1, 1, bias=False) for c in in_channels])


class DPTDecoder(nn.Module):
    """Four encoder maps (1/4 .. 1/32) -> sigmoid disparities [s0..s3] at
    H, H/2, H/4, H/8. refinenets.3 runs with one input, so its resConfUnit1
    exists (and is saved) but is never used, as in the original."""

    def __init__(self, in_channels, features: int = 96, head_channels: int = 32):
        super().__init__()
        self.scratch = Scratch(in_channels, features)
        self.refinenets = nn.ModuleList([FeatureFusionBlock(features) for _ in range(4)])
        self.heads = nn.ModuleList([
            nn.Sequential(
                nn.Conv2d(features, head_channels, 3, 1, 1), nn.ReLU(True), Interpolate(2.0),
                nn.Conv2d(head_channels, 1, 1), nn.Sigmoid(),
            )
            for _ in range(4)
        ])

    def forward(self, feats):
        rn = [conv(f) for conv, f in zip(self.scratch.layers_rn, feats, strict=True)]
        paths = [None] * 4
        paths[3] = self.refinenets[3](rn[3])
        for s in (2, 1, 0):
            paths[s] = self.refinenets[s](paths[s + 1], rn[s])
        return [self.heads[s](paths[s]) for s in range(4)]
