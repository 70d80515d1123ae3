"""Monodepth2 networks (nianticlabs/monodepth2), with its state-dict layout:
ResnetEncoder (`encoder.*`), DepthDecoder (`decoder.<i>`), PoseDecoder
(`net.<i>`), plus the optional intrinsics branch of the seed paper
(`net.4` focal, `net.5` offset) on the same pose decoder.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .. import geometry
from .resnet import ResNet

DEFAULT_DEC_CHANNELS = (16, 32, 64, 128, 256)


class ResnetEncoder(nn.Module):
    """ResNet features for one image, or for N images stacked along channels
    (the pose encoder). Normalisation (x - 0.45) / 0.225 on every channel."""

    def __init__(self, depth: int = 18, num_input_images: int = 1, width: int = 64):
        super().__init__()
        self.encoder = ResNet(depth, in_channels=3 * num_input_images, width=width)
        self.num_ch_enc = self.encoder.num_ch
        self.num_input_images = num_input_images

    def forward(self, x):
        return self.encoder.features((x - 0.45) / 0.225)


class Conv3x3(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = Conv3x3(cin, cout)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x):
        return self.nonlin(self.conv(x))


def upconv_blocks(num_ch_enc, num_ch_dec) -> list[nn.Module]:
    """Monodepth2's decoder body, `decoder.0-9`: upconv(i, 0), upconv(i, 1) for i = 4..0 (DNet's too)."""
    mods = []
    for i in range(4, -1, -1):
        cin = num_ch_enc[-1] if i == 4 else num_ch_dec[i + 1]
        mods.append(ConvBlock(cin, num_ch_dec[i]))
        cin = num_ch_dec[i] + (num_ch_enc[i - 1] if i > 0 else 0)
        mods.append(ConvBlock(cin, num_ch_dec[i]))
    return mods


class DepthDecoder(nn.Module):
    """Keys decoder.0-9: upconv(i, 0), upconv(i, 1) for i = 4..0; decoder.10-13:
    dispconv(s) for s = 0..3. Returns the sigmoid disparities [s0, s1, s2, s3]
    at H, H/2, H/4, H/8."""

    def __init__(self, num_ch_enc, num_ch_dec=DEFAULT_DEC_CHANNELS, scales=(0, 1, 2, 3)):
        super().__init__()
        self.num_ch_enc, self.num_ch_dec, self.scales = list(num_ch_enc), list(num_ch_dec), tuple(scales)
        mods = upconv_blocks(self.num_ch_enc, self.num_ch_dec)
        for s in self.scales:
            mods.append(Conv3x3(self.num_ch_dec[s], 1))
        self.decoder = nn.ModuleList(mods)

    def decoded(self, features):
        """(i, the decoder's features at scale i) for i = 4..0, after upconv(i, 1)."""
        x = features[-1]
        for k, i in enumerate(range(4, -1, -1)):
            x = self.decoder[2 * k](x)
            x = [F.interpolate(x, scale_factor=2, mode="nearest")]
            if i > 0:
                x.append(features[i - 1])
            x = self.decoder[2 * k + 1](torch.cat(x, 1))
            yield i, x

    def forward(self, features):
        disps = {}
        for i, x in self.decoded(features):
            if i in self.scales:
                disps[i] = torch.sigmoid(self.decoder[10 + self.scales.index(i)](x))
        return [disps[s] for s in sorted(disps)]


class PoseDecoder(nn.Module):
    """Monodepth2's pose decoder (net.0 squeeze, net.1-2 3x3, net.3 -> 6F),
    scaled by 0.01 and shaped (B, F, 1, 6); only frame 0 is used. With
    ``learn_intrinsics`` it adds net.4 (focal, softplus) and net.5 (offset) on
    the bottleneck: the spatial mean of net.2's output before its ReLU."""

    def __init__(self, num_ch_last: int, num_input_features: int = 1, num_frames: int = 2,
                 learn_intrinsics: bool = False):
        super().__init__()
        self.num_frames, self.learn_intrinsics = num_frames, learn_intrinsics
        mods = [
            nn.Conv2d(num_ch_last, 256, 1),
            nn.Conv2d(256 * num_input_features, 256, 3, 1, 1),
            nn.Conv2d(256, 256, 3, 1, 1),
            nn.Conv2d(256, 6 * num_frames, 1),
        ]
        if learn_intrinsics:
            mods += [nn.Conv2d(256, 2, 1), nn.Conv2d(256, 2, 1)]
        self.net = nn.ModuleList(mods)
        self.relu = nn.ReLU()

    def forward(self, last_features):
        x = torch.cat([self.relu(self.net[0](f)) for f in last_features], 1)
        x = self.net[2](self.relu(self.net[1](x)))
        bottleneck = x.mean(dim=(2, 3), keepdim=True)
        out = self.net[3](self.relu(x)).mean(3).mean(2)
        out = 0.01 * out.view(-1, self.num_frames, 1, 6)
        if not self.learn_intrinsics:
            return out, None, None
        focal = F.softplus(self.net[4](bottleneck))
        offset = self.net[5](bottleneck)
        return out, focal, offset


class Monodepth2DepthNet(nn.Module):
    """`encoder` (encoder.pth) + `decoder` (depth.pth)."""

    def __init__(self, depth: int = 18, width: int = 64, num_ch_dec=DEFAULT_DEC_CHANNELS):
        super().__init__()
        self.encoder = ResnetEncoder(depth, 1, width)
        self.decoder = DepthDecoder(self.encoder.num_ch_enc, num_ch_dec)

    def forward(self, images):
        return self.decoder(self.encoder(images))


class Monodepth2PoseNet(nn.Module):
    """`encoder` (pose_encoder.pth, 2 stacked images) + `decoder` (pose.pth).

    Monodepth2's convention: frames go in temporal order, [I_f, I_0] for a
    previous frame (offset < 0) and [I_0, I_f] for a later one; the axis-angle
    + translation output becomes T(0 -> f), inverted for f < 0. The result
    maps target-frame points into the source frame (T_src<-tgt)."""

    translation_channels = slice(3, 6)  # decoder output: [axisangle, translation]

    def __init__(self, depth: int = 18, width: int = 64, learn_intrinsics: bool = False):
        super().__init__()
        self.encoder = ResnetEncoder(depth, 2, width)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc[-1], 1, 2, learn_intrinsics)

    def forward(self, target, source, offset: int = 1):
        pair = torch.cat([source, target], 1) if offset < 0 else torch.cat([target, source], 1)
        out, focal, offset_k = self.decoder([self.encoder(pair)[-1]])
        T = geometry.transformation_from_parameters(out[:, 0, :, :3], out[:, 0, :, 3:], invert=offset < 0)
        result = {"T": T}
        if focal is not None:
            h, w = target.shape[-2:]
            result["K"] = geometry.intrinsics_from_predictions(focal, offset_k, h, w)
        return result
