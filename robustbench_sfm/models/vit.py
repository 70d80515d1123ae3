"""DeiT / ViT patch-16 encoders in plain torch with timm's parameter names
(cls_token, pos_embed, patch_embed.proj, blocks.N.{norm1, attn.qkv, attn.proj,
norm2, mlp.fc1, mlp.fc2}, norm), so timm/DeiT weight files load.

As in MT-SfMLearner: qkv bias, LayerNorm eps 1e-6, exact GELU, cls token
only (no distillation token), no classifier head.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

DEIT_SIZES = {
    "tiny": dict(embed_dim=192, depth=12, num_heads=3),
    "small": dict(embed_dim=384, depth=12, num_heads=6),
    "base": dict(embed_dim=768, depth=12, num_heads=12),
}


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, in_chans: int, embed_dim: int):
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x):
        return self.proj(x).flatten(2).transpose(1, 2)  # B x N x C


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int, qkv_bias: bool = True):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, c // self.num_heads).permute(2, 0, 3, 1, 4)
        x = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2])  # softmax(q k^T / sqrt(d)) v
        return self.proj(x.transpose(1, 2).reshape(b, n, c))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, dim: int, num_heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, num_heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))

    def forward(self, x):
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class VisionTransformer(nn.Module):
    """ViT without classifier. ``img_size`` fixes the position grid; other input
    sizes get the grid resized on the fly with the same bicubic rule."""

    def __init__(self, img_size=(192, 640), patch_size: int = 16, in_chans: int = 3, embed_dim: int = 768,
                 depth: int = 12, num_heads: int = 12, mlp_ratio: float = 4.0):
        super().__init__()
        self.patch_size, self.embed_dim = patch_size, embed_dim
        self.grid = (img_size[0] // patch_size, img_size[1] // patch_size)
        self.patch_embed = PatchEmbed(patch_size, in_chans, embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, self.grid[0] * self.grid[1] + 1, embed_dim))
        self.pos_drop = nn.Dropout(0.0)
        self.blocks = nn.ModuleList([Block(embed_dim, num_heads, mlp_ratio) for _ in range(depth)])
        self.norm = nn.LayerNorm(embed_dim, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.trunc_normal_(self.cls_token, std=0.02)
        self.apply(init_vit_weights)

    def tokens(self, x: torch.Tensor) -> torch.Tensor:
        """Patch tokens + cls, plus position embedding (resized if needed)."""
        grid = (x.shape[-2] // self.patch_size, x.shape[-1] // self.patch_size)
        t = self.patch_embed(x)
        pos = self.pos_embed if grid == self.grid else resize_pos_embed(self.pos_embed, self.grid, grid)
        t = torch.cat([self.cls_token.expand(t.shape[0], -1, -1), t], dim=1)
        return self.pos_drop(t + pos)

    def forward_hooks(self, x: torch.Tensor, hooks) -> list[torch.Tensor]:
        """Token maps (cls dropped) after the blocks in ``hooks``; the last hook
        is taken after the final norm (MT-SfMLearner's readout 'ignore')."""
        t = self.tokens(x)
        out = []
        last = len(self.blocks) - 1
        for i, blk in enumerate(self.blocks):
            t = blk(t)
            if i in hooks and i != last:
                out.append(t[:, 1:])
        if last in hooks:
            out.append(self.norm(t)[:, 1:])
        return out

    def forward(self, x):
        return self.norm(self._run(self.tokens(x)))[:, 1:]

    def _run(self, t):
        for blk in self.blocks:
            t = blk(t)
        return t


def init_vit_weights(m: nn.Module) -> None:
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)


def resize_pos_embed(pos_embed: torch.Tensor, old_grid, new_grid) -> torch.Tensor:
    """Resize a (1, 1 + h*w, C) position embedding to a new grid: bicubic,
    align_corners=False, cls position kept (DeiT -> 192x640 rule)."""
    cls, grid = pos_embed[:, :1], pos_embed[:, 1:]
    c = grid.shape[-1]
    if old_grid is None:
        side = int(math.isqrt(grid.shape[1]))
        old_grid = (side, side)
    grid = grid.reshape(1, old_grid[0], old_grid[1], c).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, size=tuple(new_grid), mode="bicubic", align_corners=False)
    grid = grid.permute(0, 2, 3, 1).reshape(1, new_grid[0] * new_grid[1], c)
    return torch.cat([cls, grid], dim=1)
