"""DNet's depth decoder (Xue et al., IROS 2020: "Toward Hierarchical Self-Supervised Monocular Absolute Depth
Estimation for Autonomous Driving Applications"): dense connected prediction (DCP), with the state-dict layout of
its release's `depth.pth`, written from the paper and the release key list.

Monodepth2's decoder body (`decoder.0-9`) and, at each scale s = 3..0, an 8-channel map of the decoder's features
(`dconv`: reflection-padded 3x3, no activation); the disparity at scale s is a reflection-padded 3x3 conv
(`dispconv`) + sigmoid over the concatenation, coarsest first, of the maps of scales 3, ..., s, each
nearest-upsampled to scale s. Heads interleaved per scale: `decoder.10 + 2s` dconv, `decoder.11 + 2s` dispconv.
(DNet's dense geometric constraint, a camera-height scale recovery, is an evaluation step outside the network:
rbsfm scores it like every monocular model, median-scaled.)
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .monodepth2 import DEFAULT_DEC_CHANNELS, Conv3x3, DepthDecoder, upconv_blocks

MAP_CHANNELS = 8


class DNetDecoder(DepthDecoder):
    def __init__(self, num_ch_enc, num_ch_dec=DEFAULT_DEC_CHANNELS):
        nn.Module.__init__(self)
        self.num_ch_enc, self.num_ch_dec, self.scales = list(num_ch_enc), list(num_ch_dec), (0, 1, 2, 3)
        mods = upconv_blocks(self.num_ch_enc, self.num_ch_dec)
        for s in self.scales:
            mods += [Conv3x3(self.num_ch_dec[s], MAP_CHANNELS), Conv3x3((4 - s) * MAP_CHANNELS, 1)]
        self.decoder = nn.ModuleList(mods)

    def forward(self, features):
        maps, disps = {}, {}
        for i, x in self.decoded(features):
            if i not in self.scales:
                continue
            maps[i] = self.decoder[10 + 2 * i](x)
            dense = [F.interpolate(maps[c], scale_factor=2 ** (c - i), mode="nearest") if c > i else maps[c]
                     for c in range(3, i - 1, -1)]
            disps[i] = torch.sigmoid(self.decoder[11 + 2 * i](torch.cat(dense, 1)))
        return [disps[s] for s in sorted(disps)]
