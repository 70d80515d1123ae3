"""APGD (Croce & Hein, ICML 2020) for any per-sample loss, L-infinity.

Auto-PGD replaces PGD's fixed step with a budget-aware schedule:

- a step of sign(grad) of size eta (per sample, starting at 2 eps), then a
  momentum step x_{k+1} = P(x_k + a (z_{k+1} - x_k) + (1 - a)(x_k - x_{k-1})),
  a = 0.75 (the first step has no momentum);
- checkpoints w_j = ceil(p_j N), p_0 = 0, p_1 = 0.22,
  p_{j+1} = p_j + max(p_j - p_{j-1} - 0.03, 0.06);
- at a checkpoint a sample's eta is halved, and it restarts from its best
  point, when (1) the loss rose in fewer than rho = 0.75 of the iterations
  since the last checkpoint, or (2) eta was not halved at the last checkpoint
  and the best loss has not improved since it;
- the best iterate of each sample is kept and returned.

Units as `pgd`: eps in 0-255 pixel units on [0, 1] images. Random restarts
(seeded by ``generator``) keep each sample's best over restarts; the first
restart starts from the clean input unless ``random_start``.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from .pgd import _check_input, eval_mode, per_sample_loss, project

MOMENTUM = 0.75
RHO = 0.75


def checkpoints(iterations: int) -> list[int]:
    """The iterations w_1 < w_2 < ... < N at which step sizes are reconsidered."""
    p = [0.0, 0.22]
    while p[-1] < 1.0:
        p.append(p[-1] + max(p[-1] - p[-2] - 0.03, 0.06))
    ws = (math.ceil(round(v * iterations, 9)) for v in p[1:])  # round: 0.57 * 100 is 57.000000000000007
    return sorted({w for w in ws if 0 < w <= iterations})


@dataclass
class APGDRecord:
    eps: float
    iterations: int
    restarts: int
    targeted: bool
    #: per restart, per iteration: the per-sample loss at that iteration's point (iteration 0: the start)
    loss: list[list[list[float]]] = field(default_factory=list)
    #: per restart, per checkpoint: (iteration, per-sample step size after it, per-sample halved?)
    schedule: list[list[tuple[int, list[float], list[bool]]]] = field(default_factory=list)
    best_loss: list[float] = field(default_factory=list)
    best_restart: list[int] = field(default_factory=list)
    gradient_evaluations: int = 0

    def as_dict(self) -> dict:
        return {"eps": self.eps, "iterations": self.iterations, "restarts": self.restarts,
                "targeted": self.targeted, "best_loss": self.best_loss, "best_restart": self.best_restart,
                "gradient_evaluations": self.gradient_evaluations}


class APGDResult(NamedTuple):
    x_adv: torch.Tensor
    record: APGDRecord


def _grad(loss_fn, x: torch.Tensor, sign: float) -> tuple[torch.Tensor, torch.Tensor]:
    x = x.detach().requires_grad_(True)
    with torch.enable_grad():
        loss = per_sample_loss(loss_fn, x)
        (g,) = torch.autograd.grad(loss.sum(), x)
    return sign * loss.detach(), g


def _one_run(x, loss_fn, radius, n_iter, sign, start, record: APGDRecord):
    """One APGD run from ``start``; returns (best x, best loss) per sample (losses in ascent sign)."""
    b = x.shape[0]
    view = (b,) + (1,) * (x.ndim - 1)
    w = checkpoints(n_iter)
    eta = torch.full((b,), 2.0 * radius, dtype=x.dtype, device=x.device)
    x_k = start.clone()
    f_k, g = _grad(loss_fn, x_k, sign)
    record.gradient_evaluations += 1
    best_x, best_f, best_g = x_k.clone(), f_k.clone(), g.clone()  # the best point's gradient: no re-evaluation
    losses = [f_k.tolist()]
    schedule = []
    x_prev = x_k.clone()
    rises = torch.zeros(b, dtype=torch.long, device=x.device)
    last_w, halved_last = 0, torch.zeros(b, dtype=torch.bool, device=x.device)
    best_at_last_w = best_f.clone()
    for k in range(n_iter):
        with torch.no_grad():
            z = project(x_k + eta.view(view) * sign * g.sign(), x, radius)  # ascend sign * loss
            a = 1.0 if k == 0 else MOMENTUM
            x_next = project(x_k + a * (z - x_k) + (1 - a) * (x_k - x_prev), x, radius)
        f_next, g_next = _grad(loss_fn, x_next, sign)
        record.gradient_evaluations += 1
        losses.append(f_next.tolist())
        rises += (f_next > f_k).long()
        improved = f_next > best_f
        best_f = torch.where(improved, f_next, best_f)
        best_x = torch.where(improved.view(view), x_next, best_x)
        best_g = torch.where(improved.view(view), g_next, best_g)
        x_prev, x_k, f_k, g = x_k, x_next, f_next, g_next
        it = k + 1
        if it in w:
            span = it - last_w
            cond1 = rises.double() < RHO * span
            cond2 = ~halved_last & (best_f <= best_at_last_w)
            halve = cond1 | cond2
            eta = torch.where(halve, eta / 2, eta)
            if halve.any():  # restart the halved samples from their best point (its loss and gradient are known)
                with torch.no_grad():
                    x_k = torch.where(halve.view(view), best_x, x_k)
                    x_prev = torch.where(halve.view(view), best_x, x_prev)
                    f_k = torch.where(halve, best_f, f_k)
                    g = torch.where(halve.view(view), best_g, g)
            schedule.append((it, eta.tolist(), halve.tolist()))
            rises.zero_()
            last_w, halved_last, best_at_last_w = it, halve, best_f.clone()
    record.loss.append(losses)
    record.schedule.append(schedule)
    return best_x, best_f


def apgd(
    x: torch.Tensor,
    loss_fn: Callable[[torch.Tensor], torch.Tensor],
    eps: float,
    *,
    iterations: int = 100,
    restarts: int = 1,
    targeted: bool = False,
    random_start: bool = False,
    generator: torch.Generator | None = None,
    models: Iterable[nn.Module] = (),
) -> APGDResult:
    """Attack the batch ``x`` (BxCxHxW in [0, 1]) on ``loss_fn(x_adv) -> (B,)``
    with APGD; each sample's best iterate over ``restarts`` runs (restart 0
    from x unless ``random_start``; the others from x + U(-eps, eps) drawn
    from ``generator``). targeted: minimise the loss."""
    _check_input(x)
    if eps < 0 or iterations < 1 or restarts < 1:
        raise ValueError(f"eps must be >= 0, iterations and restarts >= 1; got {eps}, {iterations}, {restarts}")
    radius = eps / 255.0
    sign = -1.0 if targeted else 1.0
    x = x.detach()
    record = APGDRecord(float(eps), int(iterations), int(restarts), bool(targeted))
    best_x, best_f = x.clone(), None
    best_r = torch.zeros(x.shape[0], dtype=torch.long)
    view = (x.shape[0],) + (1,) * (x.ndim - 1)
    with eval_mode(models):
        for r in range(restarts):
            if r == 0 and not random_start or radius == 0:
                start = x.clone()
            else:
                noise = torch.rand(x.shape, generator=generator, dtype=x.dtype, device="cpu").to(x.device)
                start = project(x + (2 * noise - 1) * radius, x, radius)
            bx, bf = _one_run(x, loss_fn, radius, int(iterations), sign, start, record)
            if best_f is None:
                best_x, best_f = bx, bf
            else:
                better = bf > best_f
                best_x = torch.where(better.view(view), bx, best_x)
                best_f = torch.where(better, bf, best_f)
                best_r = torch.where(better.cpu(), torch.full_like(best_r, r), best_r)
    record.best_loss = (sign * best_f).tolist()
    record.best_restart = best_r.tolist()
    return APGDResult(best_x.detach(), record)
