"""Depth metrics against hand-computed values (docs/PROTOCOLS.md §4)."""
import math

import numpy as np
import pytest
import torch

from robustbench_sfm.metrics import (
    PROTOCOLS,
    depth_errors,
    garg_crop_mask,
    per_image_depth_errors,
    resize_depth,
)

NO_CROP = dict(crop=None)


def test_hand_computed_values_without_scaling():
    gt = np.array([[1.0, 2.0], [4.0, 0.0]])  # 0 = no measurement
    pred = np.array([[2.0, 2.0], [2.0, 5.0]])
    m = depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    # valid pixels: (1,2), (2,2), (4,2)
    assert m["abs_rel"] == pytest.approx((1 + 0 + 0.5) / 3)
    assert m["sq_rel"] == pytest.approx((1 + 0 + 1) / 3)
    assert m["rmse"] == pytest.approx(math.sqrt(5 / 3))
    assert m["rmse_log"] == pytest.approx(math.log(2) * math.sqrt(2 / 3))
    # ratios 2, 1, 2: only the exact pixel is under 1.25, 1.5625 and 1.953
    assert m["a1"] == m["a2"] == m["a3"] == pytest.approx(1 / 3)


def test_thresholds_separate_a1_a2_a3():
    gt = np.array([[10.0, 10.0, 10.0, 10.0]])
    pred = np.array([[11.0, 14.0, 18.0, 25.0]])  # ratios 1.1, 1.4, 1.8, 2.5
    m = depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    assert (m["a1"], m["a2"], m["a3"]) == pytest.approx((0.25, 0.5, 0.75))


def test_median_scaling_uses_valid_pixels_only():
    gt = np.array([[1.0, 2.0], [4.0, 0.0]])
    pred = np.array([[1.0, 1.0], [1.0, 1000.0]])  # 1000 sits on a GT hole: ignored
    scaled = depth_errors(gt, pred, median_scaling=True, **NO_CROP)
    direct = depth_errors(gt, np.array([[2.0, 2.0], [2.0, 5.0]]), median_scaling=False, **NO_CROP)
    assert scaled == pytest.approx(direct)
    unscaled = depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    assert unscaled["rmse"] > scaled["rmse"]


def test_fixed_stereo_scale():
    gt = np.full((4, 4), 5.4)
    pred = np.full((4, 4), 1.0)
    m = depth_errors(gt, pred, median_scaling=False, scale=5.4, **NO_CROP)
    assert m["abs_rel"] == pytest.approx(0.0, abs=1e-12)


def test_clamp_after_scaling_and_gt_range():
    gt = np.array([[10.0, 90.0, 0.0005]])  # 90 > max_depth and 0.0005 < min_depth: invalid
    pred = np.array([[200.0, 1.0, 1.0]])
    m = depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    # only the first pixel is valid; its prediction is clamped to 80
    assert m["rmse"] == pytest.approx(70.0)
    assert m["abs_rel"] == pytest.approx(7.0)


def test_garg_crop_matches_monodepth2_for_kitti_size():
    mask = garg_crop_mask((375, 1242))
    rows, cols = np.nonzero(mask)
    assert (rows.min(), rows.max() + 1, cols.min(), cols.max() + 1) == (153, 371, 44, 1197)


def test_garg_crop_excludes_outside_pixels():
    h, w = 375, 1242
    gt = np.full((h, w), 10.0)
    pred = np.full((h, w), 10.0)
    pred[:100] = 1e6  # rows above the crop are wrong, but excluded
    m = depth_errors(gt, pred, median_scaling=False, crop="garg")
    assert m["rmse"] == pytest.approx(0.0)
    assert depth_errors(gt, pred, median_scaling=False, crop=None)["rmse"] > 1


def test_per_image_averaging_differs_from_pooled():
    gt = [np.full((1, 1), 10.0), np.full((1, 3), 10.0)]
    pred = [np.full((1, 1), 13.0), np.full((1, 3), 10.0)]
    per_image = depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    pooled = depth_errors(gt, pred, median_scaling=False, pooled=True, **NO_CROP)
    assert per_image["rmse"] == pytest.approx((3.0 + 0.0) / 2)
    assert pooled["rmse"] == pytest.approx(math.sqrt(9 / 4))


def test_batched_torch_input_matches_list_of_numpy():
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 70, size=(3, 1, 20, 30))
    gt[:, :, :5] = 0
    pred = gt * rng.uniform(0.5, 1.5, size=gt.shape)
    a = depth_errors(torch.tensor(gt), torch.tensor(pred), crop=None)
    b = depth_errors([g[0] for g in gt], [p[0] for p in pred], crop=None)
    assert a == pytest.approx(b)
    rows = per_image_depth_errors(gt, pred, crop=None)
    assert rows.shape == (3, 7)
    assert np.allclose(rows.mean(axis=0), list(a.values()))


def test_nan_or_inf_prediction_raises_naming_the_image():
    gt = np.full((2, 1, 4, 4), 10.0)
    pred = np.full((2, 1, 4, 4), 10.0)
    pred[1, 0, 2, 2] = np.nan
    with pytest.raises(ValueError, match="image 1.*non-finite"):
        depth_errors(gt, pred, crop=None)
    pred[1, 0, 2, 2] = np.inf
    with pytest.raises(ValueError, match="image 1"):
        depth_errors(gt, pred, crop=None)


def test_nonfinite_outside_valid_mask_is_ignored():
    gt = np.array([[10.0, 0.0]])
    pred = np.array([[10.0, np.nan]])
    assert depth_errors(gt, pred, **NO_CROP)["rmse"] == pytest.approx(0.0)


def test_image_without_valid_gt_is_left_out_and_all_empty_raises():
    gt = [np.zeros((2, 2)), np.full((2, 2), 10.0)]
    pred = [np.ones((2, 2)), np.full((2, 2), 12.0)]
    rows = per_image_depth_errors(gt, pred, median_scaling=False, **NO_CROP)
    assert np.isnan(rows[0]).all() and not np.isnan(rows[1]).any()
    assert depth_errors(gt, pred, median_scaling=False, **NO_CROP)["rmse"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="no image"):
        depth_errors([np.zeros((2, 2))], [np.ones((2, 2))], **NO_CROP)


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="resize"):
        depth_errors(np.ones((4, 4)), np.ones((2, 2)))


def test_presets():
    gt = np.full((10, 10), 150.0)
    pred = np.full((10, 10), 100.0)
    ddad = PROTOCOLS["ddad"].evaluate(gt, pred)  # 0 < gt < 200, no crop: valid; median scaled
    assert ddad["rmse"] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="no image"):
        PROTOCOLS["kitti_eigen"].evaluate(gt, pred)  # 150 m is beyond 80 m
    bench = PROTOCOLS["kitti_benchmark"].evaluate(gt, pred)  # no GT cap, predictions clamped to 80
    assert bench["rmse"] == pytest.approx(70.0)


def test_resize_depth_modes():
    d = torch.tensor([[[[1.0, 4.0]]]])
    # on inverse depth: 1/(mean of 1 and 0.25) at the middle
    out = resize_depth(d, (1, 3), "disp_bilinear")
    assert out.shape == (1, 1, 1, 3)
    # 2 -> 4 columns, half-pixel centres: disparities 1, 0.8125, 0.4375, 0.25, then inverted
    assert resize_depth(d, (1, 4), "disp_bilinear")[0, 0, 0].tolist() == pytest.approx(
        [1.0, 1 / 0.8125, 1 / 0.4375, 4.0])
    assert resize_depth(d, (1, 4), "nearest")[0, 0, 0].tolist() == [1.0, 1.0, 4.0, 4.0]
    ac = resize_depth(d, (1, 3), "depth_bilinear_ac")
    assert ac[0, 0, 0].tolist() == pytest.approx([1.0, 2.5, 4.0])
    assert resize_depth(np.ones((2, 2)), (4, 4)).shape == (4, 4)
