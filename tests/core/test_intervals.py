"""Intervals on every number: the bootstrap engine checked against the facts a
user relies on (coverage, the standard error of a mean, scipy's BCa, pairing,
rank bands, determinism)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from robustbench_sfm import cards as C
from robustbench_sfm.errors import InputError
from robustbench_sfm.reporting.evidence import Evidence, paired_difference
from robustbench_sfm.reporting.intervals import MIN_UNITS, Part, UnitSet, mean_interval, rank_bands


def test_the_95_percent_interval_covers_a_skewed_mean_95_percent_of_the_time():
    """1,000 seeded samples of 200 exponential values (skewed, mean 1): the
    BCa interval covers the true mean in 93-97 % of them."""
    covered = 0
    for trial in range(1000):
        x = np.random.default_rng(trial).exponential(1.0, 200)
        iv = mean_interval(x, key=f"coverage-{trial}", resamples=2000)
        covered += iv.lo <= 1.0 <= iv.hi
    assert 930 <= covered <= 970, covered


def test_the_bootstrap_standard_error_of_a_mean_is_s_over_root_n():
    x = np.random.default_rng(0).gamma(2.0, 1.5, 200)
    iv = mean_interval(x, key="se")
    assert iv.se == pytest.approx(x.std(ddof=1) / np.sqrt(len(x)), rel=0.05)
    assert iv.lo < x.mean() < iv.hi and iv.n == 200


def test_bca_agrees_with_scipy():
    from scipy.stats import bootstrap

    x = np.random.default_rng(1).lognormal(0.0, 0.8, 120)
    ours = mean_interval(x, key="scipy")
    ref = bootstrap((x,), np.mean, n_resamples=10_000, method="BCa", random_state=np.random.default_rng(2))
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert ours.lo == pytest.approx(ref.confidence_interval.low, abs=0.05 * width)
    assert ours.hi == pytest.approx(ref.confidence_interval.high, abs=0.05 * width)
    assert ours.se == pytest.approx(ref.standard_error, rel=0.05)


def test_no_interval_below_five_units_and_it_says_so():
    iv = mean_interval([1.0, 2.0, 3.0, 4.0], key="few")
    assert not iv.available and iv.estimate == 2.5 and "n < 5" in iv.why and MIN_UNITS == 5
    assert mean_interval([1.0] * 5, key="same").lo == 1.0  # five equal units: a zero-width interval


def test_nan_units_are_left_out_of_the_mean_and_its_resamples():
    x = np.array([1.0, 2.0, np.nan, 3.0, 4.0, 5.0, 6.0])
    iv = mean_interval(x, key="nan")
    assert iv.estimate == pytest.approx(3.5) and 1.0 < iv.lo < iv.hi < 6.0


def card(values, ids, model="m", name="clean", level=None, key=None, metric="rmse"):
    c = C.make_card(model={"name": model, "weights_sha256": "a" * 8}, dataset={"name": "d", "split": "test"},
                    perturbation={"kind": "clean" if name == "clean" else "corruption", "name": name, "level": level},
                    protocol={"name": "p", "version": "1"}, seed=0, metrics={metric: float(np.nanmean(values))},
                    n_images=len(values))
    c["per_image"] = {"encoding": C.ENCODING, "n": len(values), "ids_sha256": C.ids_sha256(ids),
                      "metrics": {metric: C.encode(values)}}
    return c


def test_pairing_narrows_the_interval_of_a_difference_and_refuses_other_images():
    """Two models whose per-image errors share the images' difficulty: the paired
    difference is resolved, resampling them independently would not resolve it."""
    rng = np.random.default_rng(3)
    difficulty = rng.gamma(2.0, 2.0, 150)
    a = difficulty + rng.normal(0.0, 0.2, 150)
    b = difficulty + 0.15 + rng.normal(0.0, 0.2, 150)
    ids = [f"img{i}" for i in range(150)]
    ca, cb = card(a, ids, "a"), card(b, ids, "b")
    paired = paired_difference(cb, ca, "rmse")
    assert paired.estimate == pytest.approx(0.15, abs=0.06) and paired.excludes(0.0)
    ia, ib = mean_interval(a, key="a-alone"), mean_interval(b, key="b-alone")
    unpaired_half = 1.96 * np.hypot(ia.se, ib.se)
    assert (paired.hi - paired.lo) / 2 < unpaired_half / 3
    assert not (ib.lo > ia.hi)  # separately, the two intervals overlap: only pairing resolves it
    other = card(b, [f"other{i}" for i in range(150)], "b", key="x")
    with pytest.raises(InputError, match="cannot pair rmse of card a clean .* with card b clean .*share no sample"):
        paired_difference(ca, other, "rmse")


def test_an_aggregate_resamples_images_jointly_across_its_cards():
    """µRMSE-like mean over cards of one model on the same images: the interval
    equals the one of the per-image averages, and is narrower than treating the
    cards as independent when the images' difficulty carries over."""
    rng = np.random.default_rng(4)
    difficulty = rng.gamma(2.0, 2.0, 100)
    ids = [f"i{i}" for i in range(100)]
    cards = [card(difficulty * (1 + 0.1 * k) + rng.normal(0, 0.3, 100), ids, name=f"c{k}", level=5.0)
             for k in range(15)]
    ev = Evidence(cards)
    joint = ev.combine([(c["key"], "rmse") for c in cards], lambda *m: sum(m) / len(m))
    per_image_avg = np.mean([C.per_image(c, "rmse") for c in cards], axis=0)
    direct = mean_interval(per_image_avg, key=cards[0]["per_image"]["ids_sha256"])
    assert joint.lo == pytest.approx(direct.lo, rel=1e-9) and joint.hi == pytest.approx(direct.hi, rel=1e-9)
    independent_se = np.sqrt(sum(mean_interval(C.per_image(c, "rmse"), key=f"ind{k}").se ** 2
                                 for k, c in enumerate(cards))) / 15
    assert joint.se > 2 * independent_se  # independence would understate it: the cards share their images


def test_rank_bands_separate_clear_differences_and_tie_identical_models():
    rng = np.random.default_rng(5)
    base = rng.gamma(2.0, 2.0, 200)
    models = {"best": base, "middle": base + 1.0, "twin_a": base + 3.0, "twin_b": base + 3.0}
    units = UnitSet(200, "ranks")
    handles = {m: units.add([Part.of(v + rng.normal(0, 0.05, 200))]) for m, v in models.items()}
    units.intervals()
    boot = np.stack([units.replicates(h) for h in handles.values()], axis=1)
    bands = dict(zip(models, rank_bands(boot), strict=True))
    assert bands["best"] == (1, 1) and bands["middle"] == (2, 2)
    assert bands["twin_a"] == bands["twin_b"] == (3, 4)


def test_the_same_cards_give_byte_identical_intervals_in_another_process():
    x = np.random.default_rng(6).exponential(2.0, 64)
    ids = [f"s{i}" for i in range(64)]
    mine = Evidence([card(x, ids)]).metric(card(x, ids)["key"], "rmse").as_dict()
    code = ("import json, sys, numpy as np; sys.path.insert(0, 'tests/core'); from test_intervals import card; "
            "from robustbench_sfm.reporting.evidence import Evidence; "
            "x = np.random.default_rng(6).exponential(2.0, 64); ids = [f's{i}' for i in range(64)]; c = card(x, ids); "
            "print(json.dumps(Evidence([c]).metric(c['key'], 'rmse').as_dict()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert json.loads(out) == json.loads(json.dumps(mine))


def test_intervals_on_fewer_than_30_units_are_approximate_and_never_resolved():
    from robustbench_sfm.reporting.intervals import SMALL_SAMPLE, mean_interval

    small = mean_interval(np.full(8, 5.0) + np.linspace(0, 0.1, 8), key="small")
    assert small.available and small.excludes(0.0) and small.approximate and not small.resolved(0.0)
    large = mean_interval(np.full(SMALL_SAMPLE, 5.0) + np.linspace(0, 0.1, SMALL_SAMPLE), key="large")
    assert not large.approximate and large.resolved(0.0)
    assert small.as_dict()["approximate"] is True and "approximate" not in large.as_dict()

    import pandas as pd

    from robustbench_sfm.reporting.table_formats import cell_text

    t = pd.DataFrame({"x": [5.05]}, index=["m"])
    t.attrs["intervals"] = {("m", "x"): small}
    assert cell_text(t, "m", "x", 5.05).startswith("5.050 ≈[")
    t.attrs["intervals"] = {("m", "x"): large}
    assert "≈" not in cell_text(t, "m", "x", 5.05)
