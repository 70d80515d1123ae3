"""APGD (Croce & Hein, ICML 2020) for any per-sample loss, L-infinity, as
AutoAttack's code runs it (fra31/auto-attack, `autopgd_base.py`; the facts
are in docs/PROTOCOLS.md §8.7):

- a step of sign(grad) of size eta (per sample, starting at 2 eps), then a
  momentum step x_{k+1} = P(x_k + a (z_{k+1} - x_k) + (1 - a)(x_k - x_{k-1})),
  a = 0.75 (the first step has no momentum);
- integer checkpoints: the first after max(floor(0.22 N), 1) iterations, each
  next interval max(floor(0.03 N), 1) shorter, never below max(floor(0.06 N), 1);
- at a checkpoint a sample's eta is halved, and it continues from its best
  point (with that point's gradient; the momentum term still points from the
  previous iterate, as in AutoAttack), when (1) the loss rose in at most
  rho = 0.75 of the k iterations of the interval (each iterate against the
  one before it; the first against the start), or (2) eta was not halved at
  the last checkpoint and the best loss has not improved since it;
- every restart starts at a random point of the ball (`autoattack_start`);
  ``clean_start`` adds a run from the clean input, named `clean`;
- each sample's best iterate over all runs is returned, with the best loss
  at each checkpoint and whether it was still improving at the end
  (`APGDRecord.still_improving`: the evidence that a worst case is a bound);
- ``extend`` (rbsfm's, not AutoAttack's): while a sample's best is still
  improving, the batch continues from its best points in runs twice as long
  as the one before (the first 2 N), until none is or ``extend`` iterations
  are spent; a continuation starts as AutoAttack's halving does, at the best
  point, with a fresh schedule. A sample's evidence is then its chain: its
  best run's best-so-far curve followed by the continuations'.

Units as `pgd`: eps in 0-255 pixel units on [0, 1] images. N iterations are
N + 1 gradient evaluations per run (the start's included).
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from .pgd import _check_input, eval_mode, per_sample_loss
from .starts import BestOfRuns, Generators, autoattack_start, project

MOMENTUM = 0.75
RHO = 0.75
#: still improving: the best loss rose by more than this (relative) over the last TAIL of the iterations
IMPROVING_RISE, TAIL = 0.005, 0.2


def checkpoints(iterations: int) -> list[int]:
    """AutoAttack's checkpoints: the iteration counts w_1 < w_2 < ... <= N after which eta is reconsidered."""
    n = int(iterations)
    k, shrink, floor = max(int(0.22 * n), 1), max(int(0.03 * n), 1), max(int(0.06 * n), 1)
    out, w = [], 0
    while w + k <= n:
        w += k
        out.append(w)
        k = max(k - shrink, floor)
    return out


def still_improving(curve: list[float], rise: float = IMPROVING_RISE, tail: float = TAIL) -> bool:
    """Whether a best-so-far curve (iteration 0 .. N) rose by more than ``rise`` of its
    magnitude over its last ``tail`` of the iterations."""
    n = len(curve) - 1
    if n < 1:
        return False
    start = curve[int((1.0 - tail) * n)]
    return curve[-1] - start > rise * max(abs(start), 1e-12)


@dataclass
class APGDRecord:
    eps: float
    iterations: int
    restarts: int
    targeted: bool
    starts: list[str] = field(default_factory=list)  # per run: 'clean', 'random<i>' or 'continue<i>'
    #: per run, per iteration: the per-sample loss at that iteration's point (iteration 0: the start)
    loss: list[list[list[float]]] = field(default_factory=list)
    #: per run, per checkpoint: (iteration, per-sample step size after it, per-sample halved?, best loss so far)
    schedule: list[list[tuple[int, list[float], list[bool], list[float]]]] = field(default_factory=list)
    best_loss: list[float] = field(default_factory=list)
    best_restart: list[int] = field(default_factory=list)  # index into `starts`
    gradient_evaluations: int = 0
    #: per sample, its best run among the runs before any continuation (the chain's first link)
    first_best: list[int] = field(default_factory=list)
    continuations: list[int] = field(default_factory=list)  # the iterations of each continuation run
    #: per continuation run, per sample: did it take it (only a sample still improving when it began does, so a
    #: sample's result never depends on the others in its batch)
    continued: list[list[bool]] = field(default_factory=list)
    #: per start (clean, random<i>), per sample: the best loss that run reached (how far apart the starts ended)
    start_loss: list[list[float]] = field(default_factory=list)
    def best_curve(self, run: int, sample: int) -> list[float]:
        """The best (ascent-sign) loss so far of one sample in one run, iteration 0 .. N."""
        sign = -1.0 if self.targeted else 1.0
        out, best = [], float("-inf")
        for step in self.loss[run]:
            best = max(best, sign * step[sample])
            out.append(best)
        return out

    def chain(self, sample: int) -> list[float]:
        """A sample's best-so-far curve: its best run, then each continuation (which starts at that best)."""
        first = self.first_best[sample] if self.first_best else self.best_restart[sample]
        out = self.best_curve(first, sample)
        base = len(self.starts) - len(self.continuations)
        for j, run in enumerate(range(base, len(self.starts))):
            if self.continued and not self.continued[j][sample]:
                break  # it stopped improving before this continuation: its chain ends there
            out += [max(out[-1], v) for v in self.best_curve(run, sample)[1:]]
        return out

    def still_improving(self) -> list[bool]:
        """Per sample: did its best still rise over the last 20 % of the iterations (of its chain)?"""
        return [still_improving(self.chain(s)) for s in range(len(self.best_restart))]

    def as_dict(self) -> dict:
        return {"eps": self.eps, "iterations": self.iterations, "restarts": self.restarts,
                "targeted": self.targeted, "starts": self.starts, "best_loss": self.best_loss,
                "best_restart": self.best_restart, "gradient_evaluations": self.gradient_evaluations,
                "continuations": self.continuations,
                "still_improving": self.still_improving()}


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
    w = set(checkpoints(n_iter))
    eta = torch.full((b,), 2.0 * radius, dtype=x.dtype, device=x.device)
    x_k = start.clone()
    f_k, g = _grad(loss_fn, x_k, sign)
    record.gradient_evaluations += 1
    best_x, best_f, best_g = x_k.clone(), f_k.clone(), g.clone()  # the best point's gradient: no re-evaluation
    losses = [(sign * f_k).tolist()]
    schedule = []
    x_prev = x_k.clone()
    rises = torch.zeros(b, dtype=torch.long, device=x.device)
    last_w, halved_last = 0, torch.ones(b, dtype=torch.bool, device=x.device)  # AutoAttack: no condition 2 at w_1
    best_at_last_w = best_f.clone()
    for k in range(n_iter):
        with torch.no_grad():
            z = project(x_k + eta.view(view) * sign * g.sign(), x, radius)  # ascend sign * loss
            a = 1.0 if k == 0 else MOMENTUM
            x_next = project(x_k + a * (z - x_k) + (1 - a) * (x_k - x_prev), x, radius)
        f_next, g_next = _grad(loss_fn, x_next, sign)
        record.gradient_evaluations += 1
        losses.append((sign * f_next).tolist())
        rises += (f_next > f_k).long()  # against the previous iterate's loss (not a restart point's)
        improved = f_next > best_f
        best_f = torch.where(improved, f_next, best_f)
        best_x = torch.where(improved.view(view), x_next, best_x)
        best_g = torch.where(improved.view(view), g_next, best_g)
        x_prev, x_k, f_k, g = x_k, x_next, f_next, g_next
        it = k + 1
        if it in w:
            span = it - last_w
            cond1 = rises.double() <= RHO * span
            cond2 = ~halved_last & (best_at_last_w >= best_f)
            halve = cond1 | cond2
            eta = torch.where(halve, eta / 2, eta)
            if halve.any():  # continue from the best point (its gradient is known); x_prev stays: momentum kept
                with torch.no_grad():
                    x_k = torch.where(halve.view(view), best_x, x_k)
                    g = torch.where(halve.view(view), best_g, g)
            schedule.append((it, eta.tolist(), halve.tolist(), (sign * best_f).tolist()))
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
    clean_start: bool = False,
    targeted: bool = False,
    generator: Generators = None,
    models: Iterable[nn.Module] = (),
    extend: int = 0,
) -> APGDResult:
    """Attack the batch ``x`` (BxCxHxW in [0, 1]) on ``loss_fn(x_adv) -> (B,)``
    with APGD; each sample's best iterate over ``restarts`` runs from random
    points of the ball (drawn from ``generator``: one for the batch, or one per
    sample), after one from the clean input when ``clean_start``, continued for
    up to ``extend`` iterations while a sample is still improving (each
    continuation is taken only by the samples still improving when it begins).
    targeted: minimise the loss."""
    _check_input(x)
    if eps < 0 or iterations < 1 or restarts < 0 or restarts + int(clean_start) < 1 or extend < 0:
        raise ValueError(f"eps must be >= 0, iterations >= 1, extend >= 0 and at least one run; got {eps}, "
                         f"{iterations}, extend {extend}, {restarts} restarts, clean_start={clean_start}")
    radius = eps / 255.0
    sign = -1.0 if targeted else 1.0
    x = x.detach()
    record = APGDRecord(float(eps), int(iterations), int(restarts), bool(targeted))
    best = BestOfRuns()
    starts = (["clean"] if clean_start else []) + [f"random{r}" for r in range(restarts)]
    with eval_mode(models):
        for run, name in enumerate(starts):
            start = x.clone() if name == "clean" or radius == 0 else autoattack_start(x, radius, generator)
            bx, bf = _one_run(x, loss_fn, radius, int(iterations), sign, start, record)
            best.offer(bx, bf, run)
            record.start_loss.append((sign * bf).tolist())
        record.starts, record.best_restart = list(starts), best.run.tolist()
        record.first_best = list(record.best_restart)
        left, n = int(extend), 2 * int(iterations)
        while left > 0 and radius > 0 and any(rising := record.still_improving()):
            bx, bf = _one_run(x, loss_fn, radius, min(n, left), sign, best.x.clone(), record)
            best.offer(bx, bf, len(record.starts), only=torch.tensor(rising, device=bf.device))
            record.starts.append(f"continue{len(record.continuations)}")
            record.continuations.append(min(n, left))
            record.continued.append(list(rising))
            record.best_restart = best.run.tolist()
            left, n = left - min(n, left), 2 * n
    record.best_loss = (sign * best.loss).tolist()
    return APGDResult(best.x.detach(), record)
