"""PGD step by step on losses whose gradient sign is known everywhere, so
the whole trajectory can be written down by hand."""
import pytest
import torch

import attacks


def linear(w):
    return lambda z: (z * w).sum(dim=(1, 2, 3))


@pytest.fixture
def x_and_w():
    g = torch.Generator().manual_seed(0)
    x = 0.25 + 0.5 * torch.rand(2, 3, 4, 5, generator=g, dtype=torch.float64)  # away from 0 and 1
    w = torch.randn(3, 4, 5, generator=g, dtype=torch.float64)
    return x, w


@pytest.mark.parametrize("eps, step, iterations", [(4.0, 1.0, None), (16.0, 1.0, None), (8.0, 2.5, 2), (2.0, 1.0, 7)])
@pytest.mark.parametrize("targeted", [False, True])
def test_every_pixel_moves_step_by_step_until_the_eps_ball(x_and_w, eps, step, iterations, targeted):
    x, w = x_and_w
    res = attacks.pgd(x, linear(w), eps, step=step, iterations=iterations, targeted=targeted)
    n = attacks.kurakin_iterations(eps) if iterations is None else iterations
    sign = -torch.sign(w) if targeted else torch.sign(w)
    expected = x + sign * min(n * step, eps) / 255.0  # n signed steps of step/255, stopped at the ball
    assert torch.allclose(res.x_adv, expected, atol=1e-12)
    r = res.record
    assert r.as_dict() == {"eps": eps, "step": step, "iterations": n, "targeted": targeted, "random_start": False,
                           "loss": r.loss}
    assert len(r.loss) == n and all(len(row) == 2 for row in r.loss)
    assert r.loss[0] == linear(w)(x).tolist()  # the loss at each iteration's start


def test_the_default_step_is_one_level_and_zero_iterations_change_nothing(x_and_w):
    x, w = x_and_w
    one = attacks.pgd(x, linear(w), 16.0, iterations=3)
    assert torch.allclose(one.x_adv, x + torch.sign(w) * 3 / 255.0, atol=1e-12)
    none = attacks.pgd(x, linear(w), 16.0, iterations=0)
    assert torch.equal(none.x_adv, x) and none.record.iterations == 0 and none.record.loss == []
    with pytest.raises(ValueError, match="iterations must be >= 0"):
        attacks.pgd(x, linear(w), 4.0, iterations=-1)
    for eps, step in ((4.0, 0.0), (-1.0, 1.0), (4.0, -1.0)):
        with pytest.raises(ValueError, match="eps must be >= 0 and step > 0"):
            attacks.pgd(x, linear(w), eps, step=step)
    with pytest.raises(ValueError, match=r"values must lie in \[0, 1\]"):
        attacks.pgd(x * 1.9, linear(w), 4.0)


def test_a_random_start_is_the_generators_draw_in_the_ball(x_and_w):
    x, w = x_and_w
    res = attacks.pgd(x, linear(w), 8.0, iterations=0, random_start=True, generator=torch.Generator().manual_seed(3))
    u = torch.rand(x.shape, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    assert torch.allclose(res.x_adv, x + (2 * u - 1) * 8.0 / 255.0, atol=1e-15)
    assert res.record.random_start is True and res.x_adv.dtype == torch.float64
    # eps 0: nothing to draw, the generator is left as it was
    g = torch.Generator().manual_seed(3)
    same = attacks.pgd(x, linear(w), 0.0, iterations=0, random_start=True, generator=g)
    assert torch.equal(same.x_adv, x)
    assert torch.equal(torch.rand(3, generator=g), torch.rand(3, generator=torch.Generator().manual_seed(3)))


# ----------------------------------------------------------------- the sanity checks, on cases decided by hand
def test_nonzero_gradients_counts_samples_with_a_finite_nonzero_gradient():
    x = torch.full((4, 1, 2, 2), 0.5)
    mask = torch.tensor([1.0, 1.0, 0.0, 0.0]).view(4, 1, 1, 1)  # two samples have no gradient
    c = attacks.check_nonzero_gradients(lambda z: (z * mask).sum(dim=(1, 2, 3)), x)
    assert c == {"check": "nonzero_gradients", "fraction_nonzero": 0.5, "finite": True, "ok": True}
    assert attacks.check_nonzero_gradients(lambda z: (z * mask).sum(dim=(1, 2, 3)), x, min_fraction=0.75)["ok"] is False
    nan = attacks.check_nonzero_gradients(lambda z: (z * mask).sum(dim=(1, 2, 3)) * torch.sqrt(z - 0.5).sum(), x)
    assert nan["finite"] is False and nan["ok"] is False and nan["fraction_nonzero"] == 0.0
    unused = attacks.check_nonzero_gradients(lambda z: torch.zeros(4, requires_grad=True), x)
    assert unused["fraction_nonzero"] == 0.0 and unused["finite"] is True and unused["ok"] is False


def test_deterministic_compares_repeated_forwards():
    x = torch.rand(2, 3, 4, 4)
    assert attacks.check_deterministic(lambda z: z * 2, x) == {"check": "deterministic", "max_abs_difference": 0.0,
                                                             "ok": True}
    calls = iter(range(10))
    c = attacks.check_deterministic(lambda z: z + next(calls), x, repeats=3)
    assert c["max_abs_difference"] == 2.0 and c["ok"] is False  # forwards 0, 1, 2: the worst differs by 2
    assert attacks.check_deterministic(lambda z: z + next(calls), x, repeats=1)["ok"] is True
    calls = iter(range(10))
    assert attacks.check_deterministic(lambda z: z + next(calls), x)["max_abs_difference"] == 2.0  # 3 forwards


def test_beats_random_noise_against_the_best_noise_draw(x_and_w):
    x, w = x_and_w
    loss = linear(w)
    adv = attacks.pgd(x, loss, 4.0).x_adv
    c = attacks.check_beats_random_noise(loss, x, adv, 4.0, generator=torch.Generator().manual_seed(1))
    assert c["check"] == "beats_random_noise" and c["fraction_better"] == 1.0 and c["ok"] is True
    # the reference: the best of 5 draws of the same generator
    g = torch.Generator().manual_seed(1)
    draws = [loss(attacks.project(x + (2 * torch.rand(x.shape, generator=g, dtype=x.dtype) - 1) * 4 / 255, x, 4 / 255))
             for _ in range(5)]
    assert torch.allclose(torch.tensor(c["random_loss"], dtype=torch.float64), torch.stack(draws).max(0).values)
    assert c["pgd_loss"] == loss(adv).tolist()
    # the clean input loses to the noise when ascending, wins when descending a loss it already minimises
    lost = attacks.check_beats_random_noise(loss, x, x, 4.0, generator=torch.Generator().manual_seed(1))
    assert lost["fraction_better"] == 0.0 and lost["ok"] is False
    down = attacks.pgd(x, loss, 4.0, targeted=True).x_adv
    t = attacks.check_beats_random_noise(loss, x, down, 4.0, targeted=True, generator=torch.Generator().manual_seed(1),
                                         trials=3)
    g = torch.Generator().manual_seed(1)
    draws = [loss(attacks.project(x + (2 * torch.rand(x.shape, generator=g, dtype=x.dtype) - 1) * 4 / 255, x, 4 / 255))
             for _ in range(3)]
    assert torch.allclose(torch.tensor(t["random_loss"], dtype=torch.float64), torch.stack(draws).min(0).values)
    assert t["ok"] is True
    half = attacks.check_beats_random_noise(loss, x, torch.cat([adv[:1], x[1:]]), 4.0,
                                            generator=torch.Generator().manual_seed(1))
    assert half["fraction_better"] == 0.5 and half["ok"] is True
    assert attacks.check_beats_random_noise(loss, x, torch.cat([adv[:1], x[1:]]), 4.0, min_fraction=0.6,
                                            generator=torch.Generator().manual_seed(1))["ok"] is False


def test_edge_cases_of_the_steps_and_checks(x_and_w):
    x, w = x_and_w
    w = w.clone()
    w[0, 0, :2] = 0.0  # no gradient on these pixels: they must not move
    res = attacks.pgd(x, linear(w), 4.0)
    assert torch.equal(res.x_adv[:, 0, 0, :2], x[:, 0, 0, :2])
    a, b = torch.zeros(2, 1, 2, 2), torch.tensor([1.0, 3.0]).view(2, 1, 1, 1).expand(2, 1, 2, 2)
    assert attacks.rmse_per_sample(a + 1, b).tolist() == [0.0, 2.0]
    # one pixel of gradient is enough for a sample to count; a NaN sample does not spoil the others
    pixel = torch.zeros(2, 1, 3, 3)
    pixel[0, 0, 1, 1] = 1.0
    c = attacks.check_nonzero_gradients(lambda z: (z * pixel).sum(dim=(1, 2, 3)), torch.full((2, 1, 3, 3), 0.5))
    assert c["fraction_nonzero"] == 0.5
    half_nan = attacks.check_nonzero_gradients(
        lambda z: torch.stack([torch.sqrt(z[0] - 0.5).sum(), z[1].sum()]), torch.full((2, 1, 3, 3), 0.5))
    assert half_nan["fraction_nonzero"] == 0.5 and half_nan["finite"] is False
    # ties with the noise count as wins, both ways; five draws by default
    flat = lambda z: (z * 0).sum(dim=(1, 2, 3))  # noqa: E731
    for targeted in (False, True):
        assert attacks.check_beats_random_noise(flat, x, x, 4.0, targeted=targeted)["fraction_better"] == 1.0
    g = torch.Generator().manual_seed(5)
    attacks.check_beats_random_noise(linear(w), x, x, 4.0, generator=g)
    fresh = torch.Generator().manual_seed(5)
    for _ in range(5):
        torch.rand(x.shape, generator=fresh, dtype=x.dtype)
    assert torch.equal(torch.rand(4, generator=g), torch.rand(4, generator=fresh))
