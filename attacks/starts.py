"""Where an attack starts, the ball it stays in, and which of its runs it keeps: shared by `pgd` and `apgd`.

- `project`: onto the L-inf ball around x, then onto [0, 1];

- `uniform_start`: x + U(-eps, eps) per pixel (the random start of Madry
  et al.'s PGD), projected onto [0, 1];
- `autoattack_start`: AutoAttack's L-inf start: t ~ U(-1, 1) scaled so that
  each sample's largest |t| is 1, then x + eps t, clipped to [0, 1] (one
  coordinate on the ball's surface);
- `BestOfRuns`: per sample, the run with the largest (ascent-sign) loss.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch

Generators = torch.Generator | Sequence[torch.Generator] | None  # one for the batch, or one per sample


def per_sample(generator: Generators, n: int) -> list[torch.Generator] | None:
    """The per-sample generators of ``generator`` (a sequence of ``n``), or None for one batch generator."""
    if generator is None or isinstance(generator, torch.Generator):
        return None
    gens = list(generator)
    if len(gens) != n:
        raise ValueError(f"generator: {len(gens)} per-sample generators for a batch of {n}")
    return gens


def _noise(x: torch.Tensor, generator: Generators) -> torch.Tensor:
    """U(0, 1) of x's shape, drawn on the CPU (the same draws whatever the device); with one generator per
    sample each sample's draws come from its own (the same whatever else is in the batch)."""
    gens = per_sample(generator, x.shape[0])
    if gens is None:
        return torch.rand(x.shape, generator=generator, dtype=x.dtype, device="cpu").to(x.device)
    return torch.stack([torch.rand(x.shape[1:], generator=g, dtype=x.dtype, device="cpu") for g in gens]).to(x.device)


def project(x_adv: torch.Tensor, x: torch.Tensor, radius: float) -> torch.Tensor:
    """Onto the L-inf ball of `radius` (in [0, 1] units) around x, then onto [0, 1]."""
    return torch.minimum(torch.maximum(x_adv, x - radius), x + radius).clamp_(0.0, 1.0)


def uniform_start(x: torch.Tensor, radius: float, generator: Generators) -> torch.Tensor:
    return project(x + (2 * _noise(x, generator) - 1) * radius, x, radius)


def autoattack_start(x: torch.Tensor, radius: float, generator: Generators) -> torch.Tensor:
    t = 2 * _noise(x, generator) - 1
    scale = t.abs().flatten(1).max(dim=1).values.clamp_min(1e-12).view((-1,) + (1,) * (x.ndim - 1))
    return (x + radius * t / scale).clamp(0.0, 1.0)


class BestOfRuns:
    """Each sample's best run so far: its point, its loss (ascent sign) and which run it was."""

    def __init__(self) -> None:
        self.x: torch.Tensor | None = None
        self.loss: torch.Tensor | None = None
        self.run: torch.Tensor | None = None

    def offer(self, x: torch.Tensor, loss: torch.Tensor, run: int, only: torch.Tensor | None = None) -> None:
        """Take the run's point where its loss is higher (``only``: for these samples alone)."""
        if self.x is None:
            self.x, self.loss = x, loss
            self.run = torch.full((x.shape[0],), run, dtype=torch.long)
            return
        better = loss > self.loss
        if only is not None:
            better = better & only
        self.x = torch.where(better.view((-1,) + (1,) * (x.ndim - 1)), x, self.x)
        self.loss = torch.where(better, loss, self.loss)
        self.run = torch.where(better.cpu(), torch.full_like(self.run, run), self.run)
