"""L-infinity PGD (BIM / I-FGSM) over any differentiable per-sample loss.

Units follow Kurakin et al. and the seed paper: ``eps`` and ``step`` are on
the 0-255 pixel scale (eps 4 means 4/255 on a [0, 1] image). Each iteration
takes a sign-gradient step (ascending the loss when untargeted, descending it
when targeted), then projects onto the L-inf ball of radius eps/255 around the
clean input and onto [0, 1].
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from .starts import BestOfRuns, Generators, project, uniform_start


def kurakin_iterations(eps: float) -> int:
    """min(eps + 4, ceil(1.25 eps)) iterations, at least 1 (eps in 0-255 units):
    1, 1, 2, 3, 5, 10, 20 for eps = 0.25, 0.5, 1, 2, 4, 8, 16."""
    if eps < 0 or not math.isfinite(eps):
        raise ValueError(f"eps must be a finite number >= 0, got {eps}")
    return max(1, int(min(eps + 4, math.ceil(1.25 * eps))))


@dataclass
class PGDRecord:
    eps: float
    step: float
    iterations: int
    targeted: bool
    random_start: bool
    #: per iteration, the per-sample loss at that iteration's starting point
    loss: list[list[float]] = field(default_factory=list)
    restarts: int = 1
    best_restart: list[int] = field(default_factory=list)

    def as_dict(self) -> dict:
        out = {
            "eps": self.eps, "step": self.step, "iterations": self.iterations,
            "targeted": self.targeted, "random_start": self.random_start, "loss": self.loss,
        }
        if self.restarts > 1:
            out.update(restarts=self.restarts, best_restart=self.best_restart)
        return out


class PGDResult(NamedTuple):
    x_adv: torch.Tensor
    record: PGDRecord


@contextmanager
def eval_mode(models: Iterable[nn.Module]):
    """Put modules in eval mode for the attack and restore their modes after."""
    models = list(models)
    modes = [m.training for m in models]
    try:
        for m in models:
            m.eval()
        yield
    finally:
        for m, mode in zip(models, modes, strict=True):
            m.train(mode)


def _check_input(x: torch.Tensor) -> None:
    if not torch.is_tensor(x) or x.ndim != 4:
        raise ValueError(f"x: expected a BxCxHxW tensor, got {getattr(x, 'shape', type(x))}")
    if not torch.is_floating_point(x):
        raise ValueError(f"x: expected a floating tensor in [0, 1], got {x.dtype}")
    lo, hi = float(x.min()), float(x.max())
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"x: values must lie in [0, 1], got [{lo:.4g}, {hi:.4g}]")


def per_sample_loss(loss_fn: Callable, x: torch.Tensor) -> torch.Tensor:
    loss = loss_fn(x)
    if not torch.is_tensor(loss) or loss.shape != (x.shape[0],):
        raise ValueError(
            f"loss_fn must return one loss per sample (shape ({x.shape[0]},)), got "
            f"{tuple(loss.shape) if torch.is_tensor(loss) else type(loss).__name__}"
        )
    return loss


def pgd(
    x: torch.Tensor,
    loss_fn: Callable[[torch.Tensor], torch.Tensor],
    eps: float,
    *,
    step: float = 1.0,
    iterations: int | None = None,
    targeted: bool = False,
    random_start: bool = False,
    generator: Generators = None,
    models: Iterable[nn.Module] = (),
    restarts: int = 1,
) -> PGDResult:
    """Attack the batch ``x`` (BxCxHxW in [0, 1]) on ``loss_fn(x_adv) -> (B,)``.

    eps, step: 0-255 units. iterations: default ``kurakin_iterations(eps)``.
    targeted: descend the loss (it measures distance to a target) instead of
    ascending it. random_start: start from x + U(-eps, eps), drawn from
    ``generator`` (one for the batch, or one per sample). models: modules behind loss_fn, held in eval mode during
    the attack. Samples are attacked independently (the summed loss has
    per-sample gradients), parameter gradients are never computed or stored,
    and no graph survives an iteration, so memory stays flat.
    restarts: runs (restart 0 as ``random_start`` says, the others from a
    random start drawn from ``generator``), keeping each sample's final
    iterate with the best loss; the record is restart 0's, with
    ``best_restart`` per sample.
    Returns ``PGDResult(x_adv, record)``.
    """
    if restarts > 1:
        return _restarted(x, loss_fn, eps, step=step, iterations=iterations, targeted=targeted,
                          random_start=random_start, generator=generator, models=models, restarts=restarts)
    _check_input(x)
    if eps < 0 or step <= 0:
        raise ValueError(f"eps must be >= 0 and step > 0 (0-255 units), got eps={eps}, step={step}")
    n_iter = kurakin_iterations(eps) if iterations is None else int(iterations)
    if n_iter < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    radius, alpha = eps / 255.0, step / 255.0
    direction = -1.0 if targeted else 1.0
    x = x.detach()
    record = PGDRecord(float(eps), float(step), n_iter, bool(targeted), bool(random_start))
    with eval_mode(models):
        x_adv = uniform_start(x, radius, generator) if random_start and radius > 0 else x.clone()
        for _ in range(n_iter):
            x_adv.requires_grad_(True)
            with torch.enable_grad():
                loss = per_sample_loss(loss_fn, x_adv)
                (grad,) = torch.autograd.grad(loss.sum(), x_adv)
            record.loss.append(loss.detach().cpu().tolist())
            with torch.no_grad():
                x_adv = project(x_adv.detach() + direction * alpha * grad.sign(), x, radius)
    return PGDResult(x_adv.detach(), record)


def _restarted(x, loss_fn, eps, *, step, iterations, targeted, random_start, generator, models, restarts):
    best, record = BestOfRuns(), None
    sign = -1.0 if targeted else 1.0
    for r in range(int(restarts)):
        res = pgd(x, loss_fn, eps, step=step, iterations=iterations, targeted=targeted,
                  random_start=random_start or r > 0, generator=generator, models=models)
        with torch.no_grad(), eval_mode(models):
            f = sign * per_sample_loss(loss_fn, res.x_adv).detach()
        best.offer(res.x_adv, f, r)
        record = record or res.record
    record.restarts = int(restarts)
    record.best_restart = best.run.tolist()
    return PGDResult(best.x, record)
