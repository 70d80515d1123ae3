"""Sanity checks in the spirit of AutoAttack's flags, for dense-output models.

Each returns a small dict the harness can record next to a result: what was
measured, and ``ok`` (False raises a flag that the evaluation may be
unreliable: gradient masking, randomness, or a broken attack).
"""
from __future__ import annotations

from collections.abc import Callable

import torch

from .pgd import per_sample_loss
from .starts import project


def check_nonzero_gradients(
    loss_fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, *, min_fraction: float = 0.5
) -> dict:
    """The loss gradient w.r.t. the input is finite and non-zero for most samples
    (zero or NaN gradients point to quantisation or non-differentiable wrappers)."""
    xg = x.detach().clone().requires_grad_(True)
    with torch.enable_grad():
        (grad,) = torch.autograd.grad(per_sample_loss(loss_fn, xg).sum(), xg, allow_unused=True)
    if grad is None:
        frac, finite = 0.0, True
    else:
        flat = grad.flatten(1)
        finite = bool(torch.isfinite(flat).all())
        frac = float(((flat != 0).any(dim=1) & torch.isfinite(flat).all(dim=1)).float().mean())
    return {"check": "nonzero_gradients", "fraction_nonzero": frac, "finite": finite,
            "ok": finite and frac >= min_fraction}


def check_deterministic(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, *, repeats: int = 3) -> dict:
    """Repeated forward passes give identical outputs (a randomised model needs
    EoT, not plain PGD)."""
    with torch.no_grad():
        first = fn(x)
        diffs = [float((fn(x) - first).abs().max()) for _ in range(repeats - 1)]
    worst = max(diffs) if diffs else 0.0
    return {"check": "deterministic", "max_abs_difference": worst, "ok": worst == 0.0}


def check_beats_random_noise(
    loss_fn: Callable[[torch.Tensor], torch.Tensor],
    x: torch.Tensor,
    x_adv: torch.Tensor,
    eps: float,
    *,
    targeted: bool = False,
    trials: int = 5,
    generator: torch.Generator | None = None,
    min_fraction: float = 0.5,
) -> dict:
    """PGD's loss beats the best of `trials` uniform-noise draws of the same eps
    on most samples (ascending for untargeted, descending for targeted)."""
    radius = eps / 255.0
    with torch.no_grad():
        adv = per_sample_loss(loss_fn, x_adv)
        best = None
        for _ in range(trials):
            noise = torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device)
            loss = per_sample_loss(loss_fn, project(x + (2 * noise - 1) * radius, x, radius))
            best = loss if best is None else (torch.minimum(best, loss) if targeted else torch.maximum(best, loss))
    wins = (adv <= best) if targeted else (adv >= best)
    frac = float(wins.float().mean())
    return {"check": "beats_random_noise", "fraction_better": frac, "pgd_loss": adv.tolist(),
            "random_loss": best.tolist(), "ok": frac >= min_fraction}
