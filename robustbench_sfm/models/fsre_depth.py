"""FSRE-Depth's decoder (Jung, Park & Yoo, ICCV 2021: "Fine-grained Semantics-aware Representation Enhancement
for Self-supervised Monocular Depth Estimation"): cross-modal attention (CMA) between a depth decoder and a
19-class segmentation decoder, with the state-dict layout of its release's `decoder.pth`, written from the
paper and the release key list.

Two Monodepth2 decoder bodies run level by level on the same encoder features (`depth_decoder.decoder.0-9`,
`seg_decoder.decoder.0-9`). After upconv(i, 1) at levels i = 4, 3, 2 both features are replaced by
cross-attention outputs computed from the pair before it (`att_d_to_s[i - 1]` gives the new depth feature,
`att_s_to_d[i - 1]` the new segmentation one): with the feature that is replaced as the key and value and the
other as the query, 1x1 convs (bias) map each to 4 heads of 2c channels; per pixel, each head's score is the
sum over its channels of query x key over sqrt(8c), softmax over the 4 heads; the heads' values weighted by
it and summed (2c channels) -> 1x1 conv (no bias) + BN -> c; the output is a 3x3 conv block (reflection pad,
ELU) + 1x1 conv (bias) over the concatenation of the key and that. Disparities: sigmoid of the depth head
convs (`depth_decoder.decoder.10-13`). The segmentation logits (`seg_decoder.decoder.10`) are not returned,
but the segmentation path shapes the depth through the attention.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .monodepth2 import DEFAULT_DEC_CHANNELS, Conv3x3, ConvBlock, upconv_blocks

HEADS, RATIO = 4, 2.0
SEG_CLASSES = 19
#: the decoder levels whose features attend to each other (after upconv(i, 1)), and their attention key
ATTENTION_LEVELS = {4: "3", 3: "2", 2: "1"}


class CrossEmbedding(nn.Module):
    def __init__(self, c: int, heads: int = HEADS, ratio: float = RATIO):
        super().__init__()
        self.heads, self.width = heads, int(heads * c * ratio)
        self.query_conv = nn.Conv2d(c, self.width, 1)
        self.key_conv = nn.Conv2d(c, self.width, 1)
        self.value_conv = nn.Conv2d(c, self.width, 1)
        self.W = nn.Sequential(nn.Conv2d(int(c * ratio), c, 1, bias=False), nn.BatchNorm2d(c))
        self.fuse = nn.Sequential(ConvBlock(2 * c, c), nn.Conv2d(c, c, 1))

    def forward(self, key: torch.Tensor, query: torch.Tensor) -> torch.Tensor:
        b, _, h, w = query.shape

        def heads(t):
            return t.view(b, self.heads, -1, h, w)

        q, k, v = heads(self.query_conv(query)), heads(self.key_conv(key)), heads(self.value_conv(key))
        weight = torch.softmax((q * k).sum(dim=2) / math.sqrt(self.width), dim=1).unsqueeze(2)
        return self.fuse(torch.cat([key, self.W((v * weight).sum(dim=1))], 1))


class _Body(nn.Module):
    def __init__(self, num_ch_enc, heads: list[nn.Module]):
        super().__init__()
        self.decoder = nn.ModuleList(upconv_blocks(list(num_ch_enc), list(DEFAULT_DEC_CHANNELS)) + heads)


class CMADecoder(nn.Module):
    def __init__(self, num_ch_enc):
        super().__init__()
        dec = DEFAULT_DEC_CHANNELS
        self.depth_decoder = _Body(num_ch_enc, [Conv3x3(dec[s], 1) for s in range(4)])
        self.seg_decoder = _Body(num_ch_enc, [Conv3x3(dec[0], SEG_CLASSES)])
        widths = {"3": dec[4], "2": dec[3], "1": dec[2]}  # the features after upconv(i, 1) at levels 4, 3, 2
        self.att_d_to_s = nn.ModuleDict({k: CrossEmbedding(c) for k, c in widths.items()})
        self.att_s_to_d = nn.ModuleDict({k: CrossEmbedding(c) for k, c in widths.items()})

    def forward(self, features):
        d = s = features[-1]
        dd, sd = self.depth_decoder.decoder, self.seg_decoder.decoder
        disps = {}
        for k, i in enumerate(range(4, -1, -1)):
            skip = [features[i - 1]] if i > 0 else []
            d = dd[2 * k + 1](torch.cat([F.interpolate(dd[2 * k](d), scale_factor=2, mode="nearest"), *skip], 1))
            s = sd[2 * k + 1](torch.cat([F.interpolate(sd[2 * k](s), scale_factor=2, mode="nearest"), *skip], 1))
            if i in ATTENTION_LEVELS:
                key = ATTENTION_LEVELS[i]
                d, s = self.att_d_to_s[key](d, s), self.att_s_to_d[key](s, d)
            if i < 4:
                disps[i] = torch.sigmoid(dd[10 + i](d)[:, :1])
        return [disps[j] for j in range(4)]
