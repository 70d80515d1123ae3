"""CADepth's depth decoder (Yan et al., 3DV 2021: "Channel-Wise Attention-Based Network for Self-Supervised
Monocular Depth Estimation"), with the state-dict layout of its release's `depth.pth`, written from the paper
and the release key list.

Monodepth2's decoder with two additions. The structure perception module (SPM) reweights the deepest
feature's channels by their self-similarity: energy = X X^T over the positions (C x C), the attention is the
softmax (over the last axis) of rowmax(energy) - energy, and out = attention X + X; it has no parameters. The
detail emphasis module (DEM) sits before every upconv(i, 1), on the concatenation of the upsampled feature and
the skip: reflection-padded 3x3 conv (bias) + BN + ReLU, then out + out * sigmoid(1x1 conv(ReLU(1x1 conv(global
average)))). Layout: per level i = 4..0, `decoder.3k` upconv(i, 0), `decoder.3k+1` upconv(i, 1), `decoder.3k+2`
the DEM; `decoder.15-18` the disparity convs of scales 0..3.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .monodepth2 import DEFAULT_DEC_CHANNELS, Conv3x3, ConvBlock


def structure_perception(x: torch.Tensor) -> torch.Tensor:
    b, c, h, w = x.shape
    flat = x.view(b, c, h * w)
    energy = flat @ flat.transpose(1, 2)
    attention = torch.softmax(energy.amax(dim=-1, keepdim=True) - energy, dim=-1)
    return (attention @ flat).view(b, c, h, w) + x


class DetailEmphasis(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.conv1 = nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(c, c, 3), nn.BatchNorm2d(c), nn.ReLU(inplace=True))
        self.global_path = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(c, c, 1), nn.ReLU(inplace=True),
                                         nn.Conv2d(c, c, 1), nn.Sigmoid())

    def forward(self, x):
        out = self.conv1(x)
        return out + out * self.global_path(out)


class CADepthDecoder(nn.Module):
    def __init__(self, num_ch_enc, num_ch_dec=DEFAULT_DEC_CHANNELS):
        super().__init__()
        enc, dec = list(num_ch_enc), list(num_ch_dec)
        mods = []
        for i in range(4, -1, -1):
            cin = enc[-1] if i == 4 else dec[i + 1]
            width = dec[i] + (enc[i - 1] if i > 0 else 0)
            mods += [ConvBlock(cin, dec[i]), ConvBlock(width, dec[i]), DetailEmphasis(width)]
        mods += [Conv3x3(dec[s], 1) for s in range(4)]
        self.decoder = nn.ModuleList(mods)

    def forward(self, features):
        x = structure_perception(features[-1])
        disps = {}
        for k, i in enumerate(range(4, -1, -1)):
            x = [F.interpolate(self.decoder[3 * k](x), scale_factor=2, mode="nearest")]
            if i > 0:
                x.append(features[i - 1])
            x = self.decoder[3 * k + 1](self.decoder[3 * k + 2](torch.cat(x, 1)))
            if i < 4:
                disps[i] = torch.sigmoid(self.decoder[15 + i](x))
        return [disps[s] for s in range(4)]
