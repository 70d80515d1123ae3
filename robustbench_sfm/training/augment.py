"""Colour jitter for network inputs (brightness, contrast, saturation, hue),
one draw per sample shared by all its frames, from an explicit generator."""
from __future__ import annotations

import torch


def _gray(x: torch.Tensor) -> torch.Tensor:
    return (0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3])


def _shift_hue(x: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Rotate the HSV hue by ``shift`` (fraction of a turn, per sample), with
    the branch-free HSV -> RGB formula c_n = v - v s clamp(min(k, 4 - k), 0, 1),
    k = (n + 6 h) mod 6 for n = 5, 3, 1."""
    maxc, _ = x.max(1)
    minc, _ = x.min(1)
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp(min=1e-8), torch.zeros_like(maxc))
    dc = delta.clamp(min=1e-8)
    r, g, b = x[:, 0], x[:, 1], x[:, 2]
    h = torch.where(maxc == r, (g - b) / dc, torch.where(maxc == g, 2.0 + (b - r) / dc, 4.0 + (r - g) / dc))
    h = torch.where(delta > 0, h / 6.0, torch.zeros_like(h))
    h6 = ((h + shift.view(-1, 1, 1)) % 1.0) * 6.0
    out = []
    for n in (5.0, 3.0, 1.0):
        k = (n + h6) % 6.0
        out.append(maxc - maxc * s * torch.clamp(torch.minimum(k, 4.0 - k), 0.0, 1.0))
    return torch.stack(out, 1)


def color_jitter(frames: list[torch.Tensor], generator: torch.Generator, *, p: float = 0.5,
                 brightness: float = 0.2, contrast: float = 0.2, saturation: float = 0.2, hue: float = 0.1
                 ) -> list[torch.Tensor]:
    """The same random jitter applied to every frame of a sample (frames: list of Bx3xHxW)."""
    b = frames[0].shape[0]
    u = torch.rand(b, 5, generator=generator)
    apply = (u[:, 0] < p).float().view(-1, 1, 1, 1)
    fb = (1 + (2 * u[:, 1] - 1) * brightness).view(-1, 1, 1, 1)
    fc = (1 + (2 * u[:, 2] - 1) * contrast).view(-1, 1, 1, 1)
    fs = (1 + (2 * u[:, 3] - 1) * saturation).view(-1, 1, 1, 1)
    fh = (2 * u[:, 4] - 1) * hue
    n = len(frames)
    x = torch.cat(frames, 0)  # one pass over all frames, parameters repeated per frame
    rep = lambda t: t.repeat(n, *([1] * (t.dim() - 1))).to(x)  # noqa: E731
    y = (x * rep(fb)).clamp(0, 1)
    mean = _gray(y).mean(dim=(2, 3), keepdim=True)
    y = ((y - mean) * rep(fc) + mean).clamp(0, 1)
    g = _gray(y)
    y = ((y - g) * rep(fs) + g).clamp(0, 1)
    if hue > 0:
        y = _shift_hue(y, rep(fh))
    a = rep(apply)
    return list((a * y + (1 - a) * x).split(frames[0].shape[0], 0))
