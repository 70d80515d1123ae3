"""APGD, restarts and the square search against their mathematical properties."""
import math

import pytest
import torch

import attacks
from attacks.apgd import MOMENTUM, RHO, checkpoints

X = torch.full((3, 3, 8, 8), 0.5)


def test_checkpoints_follow_croce_and_hein():
    # p = 0, 0.22, 0.41, 0.57, 0.7, 0.8, 0.87, 0.93, 0.99, 1.05 -> w = ceil(p N)
    assert checkpoints(100) == [22, 41, 57, 70, 80, 87, 93, 99]
    assert checkpoints(10) == [3, 5, 6, 7, 8, 9, 10]


def test_apgd_reaches_the_corner_of_the_ball_on_a_linear_loss():
    c = torch.randn(X.shape, generator=torch.Generator().manual_seed(0))
    eps = 4.0

    def loss(x):
        return (x * c).flatten(1).sum(1)

    res = attacks.apgd(X, loss, eps, iterations=10)
    corner = X + eps / 255.0 * c.sign()
    assert torch.equal(res.x_adv, corner)
    assert (res.x_adv - X).abs().max() <= eps / 255.0 + 1e-7
    targeted = attacks.apgd(X, loss, eps, iterations=10, targeted=True)
    assert torch.equal(targeted.x_adv, X - eps / 255.0 * c.sign())


def bumpy(x):
    """Per pixel u = (x - 0.5) / eps in [-1, 1]: cos(4 pi u) + 1.5 u. A local
    maximum next to the start (u ~ 0.01, value ~ 1.0), the global one at the
    corner u = 1 (value 2.5)."""
    u = (x - 0.5) / (16 / 255.0)
    return (torch.cos(4 * math.pi * u) + 1.5 * u).flatten(1).mean(1)


def test_apgd_escapes_a_local_maximum_that_pgd_stays_in_at_equal_gradient_budget():
    pgd = attacks.pgd(X, bumpy, 16.0)  # Kurakin: 20 iterations, 20 gradients
    res = attacks.apgd(X, bumpy, 16.0, iterations=19)  # 1 + 19 gradients: the same budget
    assert res.record.gradient_evaluations == 20
    f_pgd, f_apgd = bumpy(pgd.x_adv), bumpy(res.x_adv)
    assert (f_pgd < 1.1).all() and (f_apgd > 2.4).all()


def reference_halvings(losses, n_iter):
    """The checkpoint rule, written out from the paper for one sample."""
    w = [0, *checkpoints(n_iter)]
    out, halved_last = [], False
    best = [max(losses[: i + 1]) for i in range(len(losses))]
    for j in range(1, len(w)):
        a, b = w[j - 1], w[j]
        rises = sum(losses[i + 1] > losses[i] for i in range(a, b))
        cond1 = rises < RHO * (b - a)
        cond2 = not halved_last and best[b] <= best[a]
        out.append(cond1 or cond2)
        halved_last = out[-1]
    return out


@pytest.mark.parametrize("loss_name", ["bumpy", "linear", "flat"])
def test_step_size_halves_exactly_when_the_checkpoint_condition_says(loss_name):
    c = torch.randn(X.shape, generator=torch.Generator().manual_seed(1))
    loss = {"bumpy": bumpy, "linear": lambda x: (x * c).flatten(1).sum(1),
            "flat": lambda x: 0.0 * x.flatten(1).sum(1)}[loss_name]
    n = 30
    res = attacks.apgd(X, loss, 8.0, iterations=n)
    losses = res.record.loss[0]  # iteration 0 (start) .. n, per sample
    sched = res.record.schedule[0]
    for s in range(X.shape[0]):
        per_sample = [step[s] for step in losses]
        expect = reference_halvings(per_sample, n)
        got = [h[s] for _, _, h in sched]
        assert got == expect
        eta = 2 * 8.0 / 255.0
        for (_, etas, halved) in sched:
            eta = eta / 2 if halved[s] else eta
            assert etas[s] == pytest.approx(eta)
    if loss_name == "flat":
        assert all(all(h) for _, _, h in sched)  # no progress: halve at every checkpoint


def test_restarts_keep_each_samples_best():
    target = torch.tensor([0.45, 0.55, 0.5]).view(3, 1, 1, 1)

    def loss(x):  # a different best direction per sample, found only from some random starts
        return -((x - target) ** 2).flatten(1).mean(1)

    g = torch.Generator().manual_seed(3)
    one = attacks.pgd(X, loss, 16.0, random_start=True, generator=torch.Generator().manual_seed(3))
    many = attacks.pgd(X, loss, 16.0, random_start=True, generator=g, restarts=4)
    assert (loss(many.x_adv) >= loss(one.x_adv) - 1e-9).all()
    assert len(many.record.best_restart) == 3
    ap1 = attacks.apgd(X, loss, 16.0, iterations=5)
    ap4 = attacks.apgd(X, loss, 16.0, iterations=5, restarts=4, generator=torch.Generator().manual_seed(0))
    assert (loss(ap4.x_adv) >= loss(ap1.x_adv) - 1e-9).all()
    assert ap4.record.best_loss == pytest.approx(loss(ap4.x_adv).tolist())


def test_the_square_search_raises_a_loss_without_gradients():
    def quantised(x):  # round(): zero gradient almost everywhere
        return torch.round((x - 0.5) * 255.0 / 4.0).flatten(1).abs().mean(1)

    x = X.clone().requires_grad_(True)
    (g,) = torch.autograd.grad(quantised(x).sum(), x)
    assert torch.count_nonzero(g) == 0
    res = attacks.square_search(X, quantised, 8.0, queries=30, generator=torch.Generator().manual_seed(0))
    assert (quantised(res.x_adv) > quantised(X)).all()
    assert (res.x_adv - X).abs().max() <= 8.0 / 255.0 + 1e-7
    assert res.record.forward_evaluations == 32
    again = attacks.square_search(X, quantised, 8.0, queries=30, generator=torch.Generator().manual_seed(0))
    assert torch.equal(res.x_adv, again.x_adv)  # seeded


def test_momentum_constant():
    assert MOMENTUM == 0.75 and RHO == 0.75
