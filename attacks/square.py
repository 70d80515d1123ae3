"""A square-style random search (after Andriushchenko et al.'s Square
Attack, L-infinity): gradient-free, so it still finds perturbations when a
model's gradients are zero, masked or non-finite (a quantised output).

Start from vertical stripes of +-eps (one random sign per channel and
column), or the clean input where that is worse for the model; each query
redraws a random square of side sqrt(p H W) with one random +-eps per
channel (redrawn while the window would equal the current best one: a query
that changes nothing is never spent, as in AutoAttack's code), kept for a
sample only if its loss rose. p starts at AutoAttack's 0.8 and halves at its
iteration marks (10, 50, 200, ... of 10,000), scaled to the query budget.
Every draw comes from ``generator``: one for the batch, or one per sample (then each sample's draws come
from its own, whatever else is in the batch). Units as `pgd`.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import nn

from .pgd import _check_input, eval_mode, per_sample_loss
from .starts import per_sample, project

P_INIT = 0.8  # AutoAttack's p_init for L-inf
MARKS = (10, 50, 200, 500, 1000, 2000, 4000, 6000, 8000)  # of 10,000 queries
REDRAWS = 64  # a window equal to the current best is redrawn at most this often (8 sign patterns for RGB)


@dataclass
class SquareRecord:
    eps: float
    queries: int
    accepted: list[int] = field(default_factory=list)  # per sample: queries that raised its loss
    loss: list[float] = field(default_factory=list)  # per sample: final loss
    forward_evaluations: int = 0

    def as_dict(self) -> dict:
        return {"eps": self.eps, "queries": self.queries, "accepted": self.accepted, "loss": self.loss,
                "forward_evaluations": self.forward_evaluations}


class SquareResult(NamedTuple):
    x_adv: torch.Tensor
    record: SquareRecord


def fraction(query: int, queries: int) -> float:
    """The share of pixels a square covers at this query (AutoAttack's p_selection:
    p_init while it <= 10, halved for each mark it has passed, it = query / queries * 10,000)."""
    it = int(query / max(queries, 1) * 10_000)
    halvings = sum(it > m for m in MARKS)
    return P_INIT / 2**halvings


def square_search(x: torch.Tensor, loss_fn: Callable[[torch.Tensor], torch.Tensor], eps: float, *,
                  queries: int = 100, generator: torch.Generator | None = None,
                  models: Iterable[nn.Module] = ()) -> SquareResult:
    """Maximise ``loss_fn(x_adv) -> (B,)`` over the L-inf ball with ``queries`` forward passes."""
    _check_input(x)
    if eps < 0 or queries < 0:
        raise ValueError(f"eps and queries must be >= 0, got {eps}, {queries}")
    b, c, h, w = x.shape
    # one generator per sample: each sample's squares and signs come from its own (the same whatever else is
    # in the batch); one generator: the batch's draws in turn
    gens = per_sample(generator, b) or [generator if generator is not None else torch.Generator().manual_seed(0)] * b
    radius = eps / 255.0
    x = x.detach()
    record = SquareRecord(float(eps), int(queries))

    def sign(gen, *shape):
        return (torch.randint(0, 2, shape, generator=gen) * 2 - 1).to(x.dtype).to(x.device)

    with eval_mode(models), torch.no_grad():
        if per_sample(generator, b) is None:  # (one generator: the whole batch's stripes in one draw)
            stripes = sign(gens[0], b, c, 1, w)
        else:
            stripes = torch.stack([sign(g, c, 1, w) for g in gens])
        delta = radius * stripes.expand(b, c, h, w).clone()
        x_best = project(x + delta, x, radius)
        f_best = per_sample_loss(loss_fn, x_best)
        f_clean = per_sample_loss(loss_fn, x)  # start from whichever is worse for the model: never below clean
        record.forward_evaluations += 2
        keep = f_clean > f_best
        x_best = torch.where(keep.view(b, 1, 1, 1), x, x_best)
        f_best = torch.where(keep, f_clean, f_best)
        accepted = torch.zeros(b, dtype=torch.long)
        for q in range(queries):
            side = max(1, min(h - 1 if h > 1 else 1, w, round(math.sqrt(fraction(q, queries) * h * w))))
            cand = x_best.clone()
            for i in range(b):
                r0 = int(torch.randint(0, h - side + 1, (1,), generator=gens[i]))
                c0 = int(torch.randint(0, w - side + 1, (1,), generator=gens[i]))
                window = (slice(None), slice(r0, r0 + side), slice(c0, c0 + side))
                for _ in range(REDRAWS):
                    new = (x[i][window] + radius * sign(gens[i], c, 1, 1)).clamp(0.0, 1.0)
                    if (new - x_best[i][window]).abs().max() >= 1e-7:
                        break
                cand[i][window] = new
            f = per_sample_loss(loss_fn, cand)
            record.forward_evaluations += 1
            better = f > f_best
            x_best = torch.where(better.view(b, 1, 1, 1), cand, x_best)
            f_best = torch.where(better, f, f_best)
            accepted += better.long().cpu()
    record.accepted = accepted.tolist()
    record.loss = f_best.tolist()
    return SquareResult(x_best, record)
