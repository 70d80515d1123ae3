"""Properties that hold for every input (hypothesis draws the inputs):
metric invariants, the PGD projection bounds, card round trips."""
import math

import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import attacks
from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.metrics import METRIC_NAMES, depth_errors, per_image_depth_errors

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
IDX = {n: i for i, n in enumerate(METRIC_NAMES)}

depth_maps = arrays(np.float64, st.tuples(st.integers(4, 12), st.integers(4, 12)),
                    elements=st.floats(0.5, 70.0, allow_nan=False))


@FAST
@given(gt=depth_maps)
def test_a_perfect_prediction_has_zero_error(gt):
    row = per_image_depth_errors(gt[None], gt[None], crop=None)[0]
    assert np.allclose(row[[IDX["abs_rel"], IDX["sq_rel"], IDX["rmse"], IDX["rmse_log"]]], 0.0, atol=1e-12)
    assert np.all(row[[IDX["a1"], IDX["a2"], IDX["a3"]]] == 1.0)


@FAST
@given(gt=depth_maps, noise=st.floats(0.3, 3.0), seed=st.integers(0, 2**16))
def test_thresholds_are_ordered_and_errors_non_negative(gt, noise, seed):
    rng = np.random.default_rng(seed)
    pred = gt * np.exp(rng.normal(0, noise / 3, gt.shape))
    m = depth_errors(gt[None], pred[None], crop=None, median_scaling=False, max_depth=1e9)
    assert 0.0 <= m["a1"] <= m["a2"] <= m["a3"] <= 1.0
    assert min(m["abs_rel"], m["sq_rel"], m["rmse"], m["rmse_log"]) >= 0.0
    assert m["rmse"] >= np.mean(np.abs(gt - pred)) - 1e-9  # RMSE >= MAE (Jensen)


@FAST
@given(gt=depth_maps, factor=st.floats(0.05, 20.0), seed=st.integers(0, 2**16))
def test_median_scaling_makes_metrics_blind_to_the_prediction_scale(gt, factor, seed):
    rng = np.random.default_rng(seed)
    pred = gt * np.exp(rng.normal(0, 0.2, gt.shape))
    kw = dict(crop=None, median_scaling=True, max_depth=1e9, min_depth=1e-3)
    a = depth_errors(gt[None], pred[None], **kw)
    b = depth_errors(gt[None], factor * pred[None], **kw)
    for name in METRIC_NAMES:
        assert math.isclose(a[name], b[name], rel_tol=1e-9, abs_tol=1e-12), name


@FAST
@given(gt=depth_maps, factor=st.floats(1.5, 4.0))
def test_without_median_scaling_a_scaled_prediction_is_wrong_by_that_factor(gt, factor):
    m = depth_errors(gt[None], factor * gt[None], crop=None, median_scaling=False, max_depth=1e9)
    assert math.isclose(m["abs_rel"], factor - 1.0, rel_tol=1e-9)  # |gt - f gt| / gt
    assert math.isclose(m["rmse_log"], math.log(factor), rel_tol=1e-9)
    assert m["a1"] == (1.0 if factor < 1.25 else 0.0)


@FAST
@given(b=st.integers(1, 3), h=st.integers(2, 9), w=st.integers(2, 9), eps=st.floats(0.1, 32.0),
       seed=st.integers(0, 2**16))
def test_projection_stays_in_the_eps_ball_and_the_image_range(b, h, w, eps, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 3, h, w, generator=g)
    wild = x + 4 * (torch.rand(b, 3, h, w, generator=g) - 0.5)
    r = eps / 255.0
    p = attacks.project(wild, x, r)
    assert (p - x).abs().max() <= r + 1e-6 and p.min() >= 0 and p.max() <= 1
    inside = (wild - x).abs().le(r) & wild.ge(0) & wild.le(1)
    assert torch.equal(p[inside], wild[inside])  # points already allowed are left alone


@settings(max_examples=15, deadline=None)
@given(eps=st.sampled_from([0.25, 1.0, 4.0, 16.0]), targeted=st.booleans(), seed=st.integers(0, 2**16))
def test_pgd_output_respects_eps_for_any_loss(eps, targeted, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(2, 3, 6, 7, generator=g)
    w = torch.randn(3, 6, 7, generator=g)

    def loss(z):  # linear: every signed step moves it the asked way, so the direction is checkable
        return (z * w).sum(dim=(1, 2, 3))

    res = attacks.pgd(x, loss, eps, targeted=targeted)
    assert (res.x_adv - x).abs().max() <= eps / 255.0 + 1e-6
    assert res.x_adv.min() >= 0 and res.x_adv.max() <= 1
    moved = loss(res.x_adv) - loss(x)
    assert bool((moved < 0).all()) if targeted else bool((moved > 0).all())


floats = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(metrics=st.dictionaries(st.sampled_from(["abs_rel", "rmse", "a1", "t_err", "fx_err"]), floats, min_size=1),
       level=st.one_of(st.none(), st.floats(0.25, 255)), seed=st.integers(0, 10**6),
       name=st.text("abcdefghij_-@ ", min_size=1, max_size=12))
def test_a_card_reads_back_as_written(tmp_path, metrics, level, seed, name):
    card = cards.make_card(model={"name": name, "weights_sha256": None, "weights": "plugin"},
                       dataset={"name": "synthetic", "split": "test"},
                       perturbation={"kind": "attack" if level else "clean", "name": "pgd" if level else "clean",
                                     "level": level},
                       protocol={"name": "p", "version": "1"}, seed=seed, metrics=metrics, n_images=3)
    path = R.write_card(card, tmp_path)
    back = R.read_card(path)
    assert back == card and back["key"] == card["key"]
    assert R.ResultsStore(tmp_path).lookup(card)["metrics"] == metrics
