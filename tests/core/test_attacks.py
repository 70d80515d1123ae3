"""attacks: PGD and flip attacks against their mathematical properties."""
import pytest
import torch
from torch import nn

import attacks
from attacks import (
    check_beats_random_noise,
    check_deterministic,
    check_nonzero_gradients,
    flip_horizontal,
    flip_target_loss,
    flip_vertical,
    kurakin_iterations,
    pgd,
)

EPS_GRID = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)


def small_net(seed=0):
    torch.manual_seed(seed)
    return nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.ReLU(), nn.Conv2d(8, 1, 3, padding=1), nn.Softplus())


def batch(b=4, h=16, w=24, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 3, h, w, generator=g)


def test_kurakin_rule():
    assert [kurakin_iterations(e) for e in EPS_GRID] == [1, 1, 2, 3, 5, 10, 20]
    assert kurakin_iterations(32) == 36  # eps + 4 branch
    assert kurakin_iterations(0) == 1
    with pytest.raises(ValueError):
        kurakin_iterations(-1)


@pytest.mark.parametrize("eps", [1.0, 4.0, 16.0])
def test_linear_loss_one_step_is_eps_sign_w(eps):
    x = batch(2)
    w = torch.randn_like(x[0])
    loss = lambda z: (z * w).flatten(1).sum(1)  # noqa: E731
    adv, rec = pgd(x, loss, eps, step=eps, iterations=1)
    expected = (x + eps / 255 * w.sign()).clamp(0, 1)
    assert torch.allclose(adv, expected, atol=1e-7)
    # with the paper's schedule (step 1, N(eps) steps) a linear loss also ends on the corner
    adv_k, rec_k = pgd(x, loss, eps)
    assert rec_k.iterations == kurakin_iterations(eps)
    assert torch.allclose(adv_k, expected, atol=1e-6)
    # targeted descends: the opposite corner
    adv_t, _ = pgd(x, loss, eps, step=eps, iterations=1, targeted=True)
    assert torch.allclose(adv_t, (x - eps / 255 * w.sign()).clamp(0, 1), atol=1e-7)


@pytest.mark.parametrize("eps", EPS_GRID)
def test_linf_bound_and_range_hold(eps):
    net = small_net()
    x = batch()
    x[0, :, :4] = 0.0
    x[1, :, :4] = 1.0  # at the range limits
    adv, rec = pgd(x, lambda z: net(z).flatten(1).mean(1), eps, random_start=True,
                   generator=torch.Generator().manual_seed(1), models=[net])
    assert float((adv - x).abs().max()) <= eps / 255 + 1e-7
    assert float(adv.min()) >= 0 and float(adv.max()) <= 1
    assert rec.iterations == kurakin_iterations(eps) == len(rec.loss)


def test_untargeted_increases_loss_on_conv_net():
    net = small_net()
    x = batch()
    loss = lambda z: net(z).flatten(1).mean(1)  # noqa: E731
    adv, rec = pgd(x, loss, 8.0, models=[net])
    with torch.no_grad():
        assert bool((loss(adv) > loss(x)).all())
    assert rec.loss[-1][0] > rec.loss[0][0]


def test_targeted_flip_lowers_distance_to_target():
    net = small_net(3)
    x = batch(3)
    for flip in ("h", "v"):
        loss = flip_target_loss(net, x, flip)
        adv, rec = pgd(x, loss, 8.0, targeted=True, models=[net])
        with torch.no_grad():
            before, after = loss(x), loss(adv)
        assert bool((after < before).all()), flip


def test_flip_helpers():
    d = torch.arange(6.0).reshape(1, 1, 2, 3)
    assert flip_horizontal(d)[0, 0].tolist() == [[2, 1, 0], [5, 4, 3]]
    assert flip_vertical(d)[0, 0].tolist() == [[3, 4, 5], [0, 1, 2]]
    loss = flip_target_loss(lambda z: z[:, :1], torch.rand(2, 3, 4, 4), "h")
    assert loss.target.shape == (2, 1, 4, 4)
    with pytest.raises(ValueError, match="direction"):
        flip_target_loss(lambda z: z, torch.rand(1, 3, 4, 4), "x")


def test_samples_in_a_batch_are_independent():
    net = small_net()
    x = batch(8)
    loss = lambda z: net(z).flatten(1).mean(1)  # noqa: E731
    together, _ = pgd(x, loss, 4.0, models=[net])
    alone = torch.cat([pgd(x[i : i + 1], loss, 4.0, models=[net])[0] for i in range(8)])
    assert torch.allclose(together, alone, atol=1e-7)


def test_eval_mode_no_param_grads_no_graph():
    net = nn.Sequential(nn.Conv2d(3, 4, 3, padding=1), nn.BatchNorm2d(4), nn.Conv2d(4, 1, 1))
    net.train()
    seen = []

    def loss(z):
        seen.append((z.is_leaf, net.training))
        return net(z).flatten(1).mean(1)

    adv, _ = pgd(batch(), loss, 4.0, models=[net])
    assert all(leaf and not training for leaf, training in seen)  # a fresh leaf each step, eval mode
    assert net.training  # restored
    assert all(p.grad is None for p in net.parameters())
    assert adv.grad_fn is None and not adv.requires_grad


def test_random_start_is_reproducible():
    net = small_net()
    loss = lambda z: net(z).flatten(1).mean(1)  # noqa: E731
    a, _ = pgd(batch(), loss, 2.0, random_start=True, generator=torch.Generator().manual_seed(5))
    b, _ = pgd(batch(), loss, 2.0, random_start=True, generator=torch.Generator().manual_seed(5))
    c, _ = pgd(batch(), loss, 2.0, random_start=True, generator=torch.Generator().manual_seed(6))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_eps_zero_returns_input():
    x = batch()
    adv, _ = pgd(x, lambda z: z.flatten(1).sum(1), 0.0)
    assert torch.equal(adv, x)


def test_bad_inputs():
    with pytest.raises(ValueError, match="one loss per sample"):
        pgd(batch(), lambda z: z.sum(), 1.0)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        pgd(batch() * 255, lambda z: z.flatten(1).sum(1), 1.0)
    with pytest.raises(ValueError, match="BxCxHxW"):
        pgd(torch.rand(3, 8, 8), lambda z: z.flatten(1).sum(1), 1.0)


def test_sanity_checks_flag_a_zero_gradient_model():
    net = small_net()
    x = batch()
    good = check_nonzero_gradients(lambda z: net(z).flatten(1).mean(1), x)
    assert good["ok"] and good["fraction_nonzero"] == 1.0
    quantised = lambda z: torch.round(z * 255).flatten(1).mean(1)  # noqa: E731  (zero gradient)
    bad = check_nonzero_gradients(quantised, x)
    assert not bad["ok"] and bad["fraction_nonzero"] == 0.0
    detached = lambda z: net(z.detach()).flatten(1).mean(1)  # noqa: E731  (no path to the input)
    assert not check_nonzero_gradients(detached, x)["ok"]


def test_sanity_checks_determinism():
    net = small_net()
    assert check_deterministic(net, batch())["ok"]
    noisy = nn.Sequential(nn.Dropout(0.5), net)
    noisy.train()
    assert not check_deterministic(noisy, batch())["ok"]


def test_pgd_beats_random_noise_and_a_broken_attack_does_not():
    net = small_net()
    x = batch()
    loss = lambda z: net(z).flatten(1).mean(1)  # noqa: E731
    adv, _ = pgd(x, loss, 4.0, models=[net])
    g = torch.Generator().manual_seed(0)
    assert check_beats_random_noise(loss, x, adv, 4.0, generator=g)["ok"]
    # an "attack" that steps the wrong way is worse than noise
    wrong, _ = pgd(x, loss, 4.0, targeted=True, models=[net])
    assert not check_beats_random_noise(loss, x, wrong, 4.0, generator=g)["ok"]


def test_package_exports():
    for name in ("kurakin_iterations", "pgd", "flip_horizontal", "flip_vertical", "flip_target_loss"):
        assert hasattr(attacks, name)


def _streams(ids, tag="x"):
    """One generator per sample, seeded by its id (as the harness seeds them: measure/inputs.sample_generators)."""
    return [torch.Generator().manual_seed(hash((tag, i)) & 0x7FFFFFFF) for i in ids]


def test_with_a_generator_per_sample_each_samples_draws_and_result_ignore_the_rest_of_its_batch():
    """Random starts, APGD (continuations included) and the square search: a sample's result is the same bits
    alone, in a pair or in a batch of four, in any order, when its draws come from its own generator."""
    torch.manual_seed(0)
    x = torch.rand(4, 3, 8, 8)
    w = torch.randn(4, 3, 8, 8)

    def loss_for(idx):  # a per-sample, non-linear loss: what sample idx[k] of the batch scores
        def loss(xa):
            return (torch.tanh(xa * w[idx]).sum(dim=(1, 2, 3)) - (xa - 0.5).pow(2).sum(dim=(1, 2, 3)))
        return loss

    from attacks.starts import autoattack_start

    ids = [0, 1, 2, 3]
    whole_start = autoattack_start(x, 4 / 255, _streams(ids))
    whole_apgd = attacks.apgd(x, loss_for(ids), 4, iterations=12, restarts=1, clean_start=True,
                              generator=_streams(ids), extend=24).x_adv
    whole_square = attacks.square_search(x, loss_for(ids), 4, queries=15, generator=_streams(ids)).x_adv
    for part in ([2], [3, 1], [1, 0, 3, 2]):
        sub = x[part]
        assert torch.equal(autoattack_start(sub, 4 / 255, _streams(part)), whole_start[part])
        got = attacks.apgd(sub, loss_for(part), 4, iterations=12, restarts=1, clean_start=True,
                           generator=_streams(part), extend=24).x_adv
        assert torch.equal(got, whole_apgd[part]), part
        sq = attacks.square_search(sub, loss_for(part), 4, queries=15, generator=_streams(part)).x_adv
        assert torch.equal(sq, whole_square[part]), part
    with pytest.raises(ValueError, match="3 per-sample generators for a batch of 4"):
        attacks.square_search(x, loss_for(ids), 4, queries=2, generator=_streams([0, 1, 2]))
