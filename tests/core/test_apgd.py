"""APGD, restarts and the square search against their mathematical properties."""
import math

import pytest
import torch
from reference_autoattack import reference_apgd, reference_start

import attacks
from attacks.apgd import MOMENTUM, RHO, checkpoints

X = torch.full((3, 3, 8, 8), 0.5)


def test_checkpoints_are_autoattacks_integer_schedule():
    # first interval floor(0.22 N), each next one floor(0.03 N) shorter, never below floor(0.06 N) (each >= 1)
    assert checkpoints(100) == [22, 41, 57, 70, 80, 87, 93, 99]
    assert checkpoints(10) == [2, 3, 4, 5, 6, 7, 8, 9, 10]  # the paper's ceil(p N) gives 3, 5, 6, ...
    assert checkpoints(20) == [4, 7, 9, *range(10, 21)]  # 4, 3, 2, then 1 (floor(0.06 N) = 1)
    assert checkpoints(50) == [11, 21, 30, 38, 45]  # 11, 10, 9, 8, 7; the next (6) would pass 50
    assert checkpoints(1) == [1]


def test_apgd_reaches_the_corner_of_the_ball_on_a_linear_loss():
    c = torch.randn(X.shape, generator=torch.Generator().manual_seed(0))
    eps = 4.0

    def loss(x):
        return (x * c).flatten(1).sum(1)

    res = attacks.apgd(X, loss, eps, iterations=10, restarts=0, clean_start=True)
    corner = X + eps / 255.0 * c.sign()
    assert torch.equal(res.x_adv, corner)
    assert (res.x_adv - X).abs().max() <= eps / 255.0 + 1e-7
    targeted = attacks.apgd(X, loss, eps, iterations=10, targeted=True, restarts=0, clean_start=True)
    assert torch.equal(targeted.x_adv, X - eps / 255.0 * c.sign())


def bumpy(x):
    """Per pixel u = (x - 0.5) / eps in [-1, 1]: cos(4 pi u) + 1.5 u. A local
    maximum next to the start (u ~ 0.01, value ~ 1.0), the global one at the
    corner u = 1 (value 2.5)."""
    u = (x - 0.5) / (16 / 255.0)
    return (torch.cos(4 * math.pi * u) + 1.5 * u).flatten(1).mean(1)


def test_apgd_escapes_a_local_maximum_that_pgd_stays_in_at_equal_gradient_budget():
    pgd = attacks.pgd(X, bumpy, 16.0)  # Kurakin: 20 iterations, 20 gradients
    res = attacks.apgd(X, bumpy, 16.0, iterations=19, restarts=0, clean_start=True)  # 1 + 19 gradients: the same
    assert res.record.gradient_evaluations == 20
    f_pgd, f_apgd = bumpy(pgd.x_adv), bumpy(res.x_adv)
    assert (f_pgd < 1.1).all() and (f_apgd > 2.4).all()


def landscape(seed):
    """A random smooth landscape per sample: sums of sinusoids of the pixels, with rises after restarts."""
    g = torch.Generator().manual_seed(seed)
    freq, phase, tilt = (torch.rand(X.shape, generator=g) * 40 + 5, torch.rand(X.shape, generator=g) * 6.28,
                         torch.randn(X.shape, generator=g))

    def loss(x):
        return (torch.sin(freq * x + phase) + 0.3 * tilt * x).flatten(1).mean(1)
    return loss


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("n", [10, 20, 50])
def test_apgd_is_autoattacks_loop_step_for_step(seed, n):
    """Same iterates, same halvings, same best point as AutoAttack's loop written out
    independently, on landscapes whose losses rise and fall after restarts."""
    loss = landscape(seed)
    x = torch.rand(X.shape, generator=torch.Generator().manual_seed(100 + seed)) * 0.8 + 0.1
    res = attacks.apgd(x, loss, 8.0, iterations=n, restarts=0, clean_start=True)
    ref_x, ref_loss, ref_halvings = reference_apgd(x, loss, 8.0, n, x.clone())
    got = [(it, halved) for it, _, halved, _ in res.record.schedule[0]]
    assert got == ref_halvings
    assert torch.allclose(res.x_adv, ref_x, atol=1e-6)
    assert res.record.best_loss == pytest.approx(ref_loss.tolist(), abs=1e-6)
    assert res.record.gradient_evaluations == n + 1


def test_every_restart_starts_at_a_random_point_of_the_ball_as_autoattack_draws_it():
    from attacks.starts import autoattack_start

    g = torch.Generator().manual_seed(5)
    start = autoattack_start(X, 8 / 255.0, g)
    assert torch.equal(start, reference_start(X, 8.0, torch.Generator().manual_seed(5)))
    d = (start - X).flatten(1).abs().max(1).values
    assert torch.allclose(d, torch.full_like(d, 8 / 255.0))  # one coordinate on the surface, per sample
    loss = landscape(3)
    res = attacks.apgd(X, loss, 8.0, iterations=10, restarts=2, generator=torch.Generator().manual_seed(5))
    assert res.record.starts == ["random0", "random1"]
    ref_x, _, _ = reference_apgd(X, loss, 8.0, 10, autoattack_start(X, 8 / 255.0, torch.Generator().manual_seed(5)))
    first = res.record.loss[0][0]  # restart 0 began where AutoAttack's draw puts it
    assert first == pytest.approx(loss(autoattack_start(X, 8 / 255.0, torch.Generator().manual_seed(5))).tolist())
    with_clean = attacks.apgd(X, loss, 8.0, iterations=10, restarts=1, clean_start=True,
                              generator=torch.Generator().manual_seed(5))
    assert with_clean.record.starts == ["clean", "random0"]
    assert with_clean.record.loss[0][0] == pytest.approx(loss(X).tolist())


def test_still_improving_reads_the_last_fifth_of_the_best_curve():
    assert attacks.still_improving([1.0] * 8 + [1.0, 1.02]) is True
    assert attacks.still_improving([0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.004]) is False
    assert attacks.still_improving([-2.0] * 9 + [-1.9]) is True  # magnitudes, also for negative losses
    flat = attacks.apgd(X, lambda x: 0.0 * x.flatten(1).sum(1), 8.0, iterations=10)
    assert flat.record.still_improving() == [False] * 3
    c = torch.randn(X.shape, generator=torch.Generator().manual_seed(0))
    linear = attacks.apgd(X, lambda x: (x * c).flatten(1).sum(1), 8.0, iterations=10, clean_start=True,
                          restarts=0)
    assert not any(linear.record.still_improving())  # the first step reaches the corner: converged
    rec = attacks.APGDRecord(8.0, 10, 1, False, starts=["clean", "random0"], best_restart=[1, 0])
    rec.loss = [[[1.0, 5.0]] * 11, [[1.0, 1.0]] * 9 + [[2.0, 1.0], [3.0, 1.0]]]  # sample 0's best run still climbs
    assert rec.still_improving() == [True, False]
    targeted = attacks.APGDRecord(8.0, 10, 1, True, starts=["random0"], best_restart=[0])
    targeted.loss = [[[5.0]] * 9 + [[4.0], [3.0]]]  # a targeted loss falling at the end: still improving
    assert targeted.still_improving() == [True]


def test_extend_continues_a_still_rising_attack_from_its_best_point_until_it_stops():
    loss = landscape(0)  # at 10 iterations one sample is still rising
    plain = attacks.apgd(X, loss, 16.0, iterations=10, restarts=0, clean_start=True)
    assert any(plain.record.still_improving()) and plain.record.continuations == []
    longer = attacks.apgd(X, loss, 16.0, iterations=10, restarts=0, clean_start=True, extend=600)
    rec = longer.record
    assert rec.continuations == [20, 40]  # twice as long each time, and no further once none is rising
    assert not any(rec.still_improving())
    assert rec.starts == ["clean", "continue0", "continue1"]
    assert rec.gradient_evaluations == 11 + 21 + 41
    assert (loss(longer.x_adv) >= loss(plain.x_adv) - 1e-9).all()  # it starts at the best point: never worse
    assert rec.best_loss == pytest.approx(loss(longer.x_adv).tolist())
    first = plain.record.still_improving()
    assert rec.continued[0] == first  # a continuation is taken by the samples still rising when it begins
    for s in range(3):  # the evidence is the chain: the first run's best-so-far curve, then the continuations' it took
        chain = rec.chain(s)
        taken = sum(n for n, took in zip(rec.continuations, rec.continued, strict=True) if took[s])
        assert len(chain) == 11 + taken and chain[:11] == rec.best_curve(0, s)
        assert all(b >= a for a, b in zip(chain, chain[1:], strict=False))
        if not first[s]:  # settled at 10 iterations: it keeps its point, whatever its batch goes on to do
            assert torch.equal(longer.x_adv[s], plain.x_adv[s])
    capped = attacks.apgd(X, loss, 16.0, iterations=10, restarts=0, clean_start=True, extend=25)
    assert capped.record.continuations == [20, 5]  # the extension is spent: what is still rising says so
    converged = attacks.apgd(X, landscape(6), 16.0, iterations=10, restarts=0, clean_start=True, extend=600)
    assert converged.record.continuations == [] and converged.record.gradient_evaluations == 11
    with pytest.raises(ValueError, match="extend"):
        attacks.apgd(X, loss, 16.0, extend=-1)


def test_restarts_keep_each_samples_best():
    target = torch.tensor([0.45, 0.55, 0.5]).view(3, 1, 1, 1)

    def loss(x):  # a different best direction per sample, found only from some random starts
        return -((x - target) ** 2).flatten(1).mean(1)

    g = torch.Generator().manual_seed(3)
    one = attacks.pgd(X, loss, 16.0, random_start=True, generator=torch.Generator().manual_seed(3))
    many = attacks.pgd(X, loss, 16.0, random_start=True, generator=g, restarts=4)
    assert (loss(many.x_adv) >= loss(one.x_adv) - 1e-9).all()
    assert len(many.record.best_restart) == 3
    ap1 = attacks.apgd(X, loss, 16.0, iterations=5, restarts=0, clean_start=True)
    ap4 = attacks.apgd(X, loss, 16.0, iterations=5, restarts=3, clean_start=True,
                       generator=torch.Generator().manual_seed(0))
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
