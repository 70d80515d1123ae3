"""MobileNetV3-Large features (Howard et al., ICCV 2019) as Lite-HR-Depth's encoder reads them, with the
parameter names of its release (`encoder.features.<i>...`): written from the paper's Table 1 and the
release key list.

The stem is a 3x3 stride-2 conv to 16 channels + BN + h-swish; then 15 inverted residuals (kernel, expansion,
out channels, squeeze-excite, h-swish, stride) as below, expansion widths rounded to multiples of 8. A block
whose expansion is 1 has no pointwise expansion: depthwise conv, BN, activation, SE, pointwise projection, BN;
the others: pointwise expansion, BN, activation, depthwise, BN, SE, activation, projection, BN (the SE sits
before the activation there). SE: global average -> Linear (bias) to a quarter (rounded to 8) -> ReLU ->
Linear (bias) -> h-sigmoid. A block adds its input when its stride is 1 and its width is unchanged. No final
1x1 conv, no classifier. The five features are the stem's (16 @ 1/2) and those after blocks 2, 4, 7 and 15
(24 @ 1/4, 40 @ 1/8, 80 @ 1/16, 160 @ 1/32); the input is normalised (x - 0.45) / 0.225 first.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

#: kernel, expansion, out channels, squeeze-excite, h-swish, stride
BLOCKS = ((3, 1, 16, 0, 0, 1), (3, 4, 24, 0, 0, 2), (3, 3, 24, 0, 0, 1), (5, 3, 40, 1, 0, 2), (5, 3, 40, 1, 0, 1),
          (5, 3, 40, 1, 0, 1), (3, 6, 80, 0, 1, 2), (3, 2.5, 80, 0, 1, 1), (3, 2.3, 80, 0, 1, 1),
          (3, 2.3, 80, 0, 1, 1), (3, 6, 112, 1, 1, 1), (3, 6, 112, 1, 1, 1), (5, 6, 160, 1, 1, 2),
          (5, 6, 160, 1, 1, 1), (5, 6, 160, 1, 1, 1))
#: the feature after features[0], [1:3], [3:5], [5:8], [8:]
STAGE_ENDS = (1, 3, 5, 8, 16)


def divisible(v: float, divisor: int = 8) -> int:
    """The nearest multiple of ``divisor`` (at least ``divisor``), never more than 10 % below ``v``."""
    new = max(divisor, int(v + divisor / 2) // divisor * divisor)
    return new + divisor if new < 0.9 * v else new


class HSigmoid(nn.Module):
    def forward(self, x):
        return F.relu6(x + 3) / 6


class HSwish(nn.Module):
    def forward(self, x):
        return x * F.relu6(x + 3) / 6


class SqueezeExcite(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        mid = divisible(c // 4)
        self.fc = nn.Sequential(nn.Linear(c, mid), nn.ReLU(inplace=True), nn.Linear(mid, c), HSigmoid())

    def forward(self, x):
        return x * self.fc(x.mean(dim=(2, 3)))[:, :, None, None]


class InvertedResidual(nn.Module):
    def __init__(self, cin: int, hidden: int, cout: int, k: int, stride: int, se: bool, hs: bool):
        super().__init__()
        self.identity = stride == 1 and cin == cout

        def act():
            return HSwish() if hs else nn.ReLU(inplace=True)

        def depthwise():
            return [nn.Conv2d(hidden, hidden, k, stride, (k - 1) // 2, groups=hidden, bias=False),
                    nn.BatchNorm2d(hidden)]

        squeeze = SqueezeExcite(hidden) if se else nn.Identity()
        project = [nn.Conv2d(hidden, cout, 1, bias=False), nn.BatchNorm2d(cout)]
        if cin == hidden:
            layers = [*depthwise(), act(), squeeze, *project]
        else:
            layers = [nn.Conv2d(cin, hidden, 1, bias=False), nn.BatchNorm2d(hidden), act(), *depthwise(), squeeze,
                      act(), *project]
        self.conv = nn.Sequential(*layers)

    def forward(self, x):
        return x + self.conv(x) if self.identity else self.conv(x)


class MobileNetV3Features(nn.Module):
    def __init__(self):
        super().__init__()
        layers: list[nn.Module] = [nn.Sequential(nn.Conv2d(3, 16, 3, 2, 1, bias=False), nn.BatchNorm2d(16),
                                                 HSwish())]
        cin = 16
        for k, t, c, se, hs, s in BLOCKS:
            cout = divisible(c)
            layers.append(InvertedResidual(cin, divisible(cin * t), cout, k, s, bool(se), bool(hs)))
            cin = cout
        self.features = nn.Sequential(*layers)


class MobileEncoder(nn.Module):
    """Lite-HR-Depth's encoder: five MobileNetV3-Large features, finest first."""

    num_ch_enc = (16, 24, 40, 80, 160)

    def __init__(self):
        super().__init__()
        self.encoder = MobileNetV3Features()

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = (x - 0.45) / 0.225
        out, start = [], 0
        for end in STAGE_ENDS:
            x = self.encoder.features[start:end](x)
            out.append(x)
            start = end
        return out
