"""Targeted flip attacks (Wong et al. 2020; the seed paper's H and V flips).

The target is the model's own clean prediction, mirrored left-right
(horizontal: along the width, the last axis) or upside-down (vertical: along
the height). The loss is the per-sample RMSE between the current prediction
and that target; a targeted PGD descends it.
"""
from __future__ import annotations

from collections.abc import Callable

import torch


def flip_horizontal(pred: torch.Tensor) -> torch.Tensor:
    """Mirror left-right (along W, the last axis)."""
    return torch.flip(pred, dims=(-1,))


def flip_vertical(pred: torch.Tensor) -> torch.Tensor:
    """Mirror upside-down (along H, the second-to-last axis)."""
    return torch.flip(pred, dims=(-2,))


FLIPS = {"h": flip_horizontal, "v": flip_vertical}


def rmse_per_sample(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return torch.sqrt(((pred - target) ** 2).flatten(1).mean(dim=1))


def flip_target_loss(
    predict: Callable[[torch.Tensor], torch.Tensor], x_clean: torch.Tensor, direction: str
) -> Callable[[torch.Tensor], torch.Tensor]:
    """loss_fn(x) = RMSE(predict(x), flip(predict(x_clean))) per sample.

    The clean prediction is computed once, without gradients. direction: 'h' or 'v'.
    """
    if direction not in FLIPS:
        raise ValueError(f"direction: expected 'h' or 'v', got {direction!r}")
    with torch.no_grad():
        target = FLIPS[direction](predict(x_clean.detach())).detach()

    def loss_fn(x: torch.Tensor) -> torch.Tensor:
        return rmse_per_sample(predict(x), target)

    loss_fn.target = target  # type: ignore[attr-defined]
    return loss_fn
