"""Robustness aggregates against hand-computed values and RoboDepth's published table."""
import numpy as np
import pandas as pd
import pytest

from corruptions import NAMES
from robustbench_sfm.reporting import aggregates as A

# RoboDepth docs/RESULT.md, KITTI-C DEE2 per corruption (commit 3b63d25), in its column order:
# Bright Dark Fog Frost Snow Contrast Defocus Glass Motion Zoom Elastic Quant Gaussian Impulse Shot ISO Pixelate JPEG
ROBODEPTH_COLUMNS = ["brightness", "dark", "fog", "frost", "snow", "contrast", "defocus_blur", "glass_blur",
                     "motion_blur", "zoom_blur", "elastic_transform", "color_quant", "gaussian_noise",
                     "impulse_noise", "shot_noise", "iso_noise", "pixelate", "jpeg_compression"]
MONODEPTH2 = (0.119, [0.130, 0.280, 0.155, 0.277, 0.511, 0.187, 0.244, 0.242, 0.216, 0.201, 0.129, 0.193, 0.384,
                      0.389, 0.340, 0.388, 0.145, 0.196])
MONOVIT = (0.099, [0.106, 0.243, 0.116, 0.213, 0.275, 0.119, 0.180, 0.204, 0.163, 0.179, 0.118, 0.146, 0.310,
                   0.293, 0.271, 0.290, 0.162, 0.154])


def test_mrr_and_mce_reproduce_robodepths_published_scores():
    md2 = dict(zip(ROBODEPTH_COLUMNS, MONODEPTH2[1], strict=True))
    vit = dict(zip(ROBODEPTH_COLUMNS, MONOVIT[1], strict=True))
    assert A.mrr(md2, MONODEPTH2[0], names=ROBODEPTH_COLUMNS) == pytest.approx(84.456, abs=5e-4)
    assert A.mrr(vit, MONOVIT[0], names=ROBODEPTH_COLUMNS) == pytest.approx(89.148, abs=5e-4)
    ce = 100 * np.mean([vit[c] / md2[c] for c in ROBODEPTH_COLUMNS])
    assert ce == pytest.approx(79.334, abs=5e-4)
    # this benchmark's 15: defined only when all 15 exist
    md2_15 = {c: md2[c] for c in NAMES}
    assert A.mce({c: vit[c] for c in NAMES}, md2_15) == pytest.approx(100 * np.mean([vit[c] / md2[c] for c in NAMES]))
    assert A.mce({c: vit[c] for c in NAMES[:14]}, md2_15) is None


def cards(model="m", rmse=5.0, severities=(5,), abs_rel=0.2, a1=0.7, pgd=True):
    rows = [dict(model=model, weights_sha256="c", dataset="d", split="s", seed=0, kind="clean",
                 perturbation="clean", level=np.nan, rmse=rmse, abs_rel=abs_rel - 0.1, a1=a1 + 0.1)]
    for i, n in enumerate(NAMES):
        for sev in severities:
            rows.append(dict(model=model, weights_sha256="c", dataset="d", split="s", seed=0, kind="corruption",
                             perturbation=n, level=float(sev), rmse=rmse + i, abs_rel=abs_rel + 0.01 * sev, a1=a1))
    if pgd:
        for e in (0.25, 0.5, 1, 2, 4, 8, 16):
            rows.append(dict(model=model, weights_sha256="c", dataset="d", split="s", seed=0, kind="attack",
                             perturbation="pgd", level=float(e), rmse=rmse + e, abs_rel=abs_rel, a1=a1))
    return pd.DataFrame(rows)


def test_dee2_over_severities_by_hand():
    dees, clean, sevs = A.corruption_dee2(cards(severities=(1, 3, 5)))
    assert sevs == [1.0, 3.0, 5.0]
    # abs_rel mean 0.2 + 0.01 * 3 = 0.23, a1 0.7: (0.23 - 0.7 + 1) / 2
    assert dees["fog"] == pytest.approx(0.265) and clean == pytest.approx((0.1 - 0.8 + 1) / 2)


def test_mu_rmse_natural_needs_all_15():
    full = cards()
    assert A.mu_rmse_natural(full).value == pytest.approx(5.0 + 7.0)
    part = full[full["perturbation"] != "fog"]
    agg = A.mu_rmse_natural(part)
    assert agg.value is None and agg.missing == ["fog@5"]


def test_pgd_auc_by_hand_and_incomplete():
    # rmse = 5 + eps: area from 0 to 16 = 16 * 5 + 16^2 / 2
    assert A.pgd_auc(cards()).value == pytest.approx(16 * 5 + 128)
    assert A.pgd_auc(cards(pgd=False)).value is None


def test_robustness_table_with_a_baseline_and_without():
    both = pd.concat([cards("monodepth2", abs_rel=0.2), cards("other", abs_rel=0.1)])
    t = A.robustness_table(both).set_index("model")
    assert t.loc["monodepth2", "mce_15"] == pytest.approx(100.0)
    expect = 100 * ((0.15 - 0.7 + 1) / 2) / ((0.25 - 0.7 + 1) / 2)
    assert t.loc["other", "mce_15"] == pytest.approx(expect)
    # DEE2: corrupted (0.15 - 0.7 + 1) / 2 = 0.225, clean (0.0 - 0.8 + 1) / 2 = 0.1
    assert t.loc["other", "mrr_15"] == pytest.approx(100 * (1 - 0.225) / (1 - 0.1))
    alone = A.robustness_table(cards("other")).set_index("model")
    assert alone.loc["other", "mce_15"] is None and "baseline" in alone.loc["other", "incomplete"]["mce_15"][0]


def test_each_aggregates_kind_direction_tolerance_and_place_in_the_baseline_are_declared_once():
    """The metric table is the one declaration: the gate's aggregate list, the kinds its rules are scoped by and
    the leaderboard's aggregate columns all read it."""
    from robustbench_sfm.metrics.table import METRICS
    from robustbench_sfm.reporting import gate
    from robustbench_sfm.reporting.leaderboard import LEADERBOARD_METRICS

    aggs = {n: m for n, m in METRICS.items() if m.aggregate}
    assert set(gate.GATED_AGGREGATES) == {n for n, m in aggs.items() if m.in_baseline}
    assert set(gate.GATED_AGGREGATES) == {"mu_rmse_natural", "mu_rmse_flip_h", "mu_rmse_flip_v", "pgd_auc",
                                          "t_err_natural"}  # what the committed baseline holds
    assert A.AGGREGATE_KIND == {n: m.made_of for n, m in aggs.items() if m.made_of}
    assert all(m.tolerance is not None and m.better in ("lower", "higher") for m in aggs.values())
    assert all(LEADERBOARD_METRICS[m.label] == n for n, m in aggs.items())
