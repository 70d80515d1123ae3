"""measure/depth_scoring.py against hand-computed values: which protocol a
dataset gets, prediction without gradients on the model's device, batching,
per-image rows, the mean that skips images without valid GT, and
evaluate_depth restoring the model's train/eval modes."""
import math

import numpy as np
import pytest
import torch

from robustbench_sfm.data.sample import Sample
from robustbench_sfm.measure.depth_scoring import (
    batches,
    evaluate_depth,
    mean_metrics,
    predict_depth,
    protocol_of,
    score_depth,
)
from robustbench_sfm.metrics import METRIC_NAMES, get_protocol

NO_SCALING = get_protocol("ddad").with_(median_scaling=False)  # 0 < gt < 200, no crop, clamp [0, 200]


class ScaledDepth(torch.nn.Module):
    """depth = factor x (a learnable 1.0), in float64 (predict_depth must hand back float32)."""

    def __init__(self, factor: float, size=(4, 8)):
        super().__init__()
        self.one = torch.nn.Parameter(torch.ones((), dtype=torch.float64))
        self.factor, self.input_size, self.device = factor, size, torch.device("cpu")
        self.modes_seen: list[bool] = []

    def depth(self, x):
        self.modes_seen.append(self.training)
        return (x[:, :1].double() * 0 + self.factor) * self.one


def sample(i: int, gt_value: float | None, shape=(4, 8)) -> Sample:
    gt = None if gt_value is None else torch.full((1, *shape), float(gt_value))
    return Sample(f"s{i}", torch.rand(3, *shape), torch.eye(3), depth_gt=gt)


class Dataset(list):
    protocol = "ddad"


def test_the_protocol_is_the_dataset_s_unless_overridden():
    assert protocol_of(Dataset()).name == "ddad"
    assert protocol_of(Dataset(), "kitti_benchmark").name == "kitti_benchmark"
    assert protocol_of([]).name == "kitti_eigen"  # a dataset that names none: Monodepth2's Eigen


def test_predict_depth_is_float32_on_the_cpu_without_a_graph():
    model = ScaledDepth(3.0)
    out = predict_depth(model, torch.rand(2, 3, 4, 8))
    assert out.dtype == torch.float32 and out.device.type == "cpu" and not out.requires_grad
    assert torch.equal(out, torch.full((2, 1, 4, 8), 3.0))


def test_batches_cover_every_sample_once_in_order():
    assert list(batches(list(range(5)), 2)) == [[0, 1], [2, 3], [4]]
    assert list(batches(list(range(4)), 4)) == [[0, 1, 2, 3]]
    assert list(batches([], 3)) == []


def test_score_depth_rows_are_the_hand_computed_errors():
    # gt 10 m, prediction 12 m (given at half the GT resolution: a constant stays constant when resized)
    rows = score_depth(torch.full((1, 1, 2, 4), 12.0), [sample(0, 10.0)], NO_SCALING)
    expected = {"abs_rel": 0.2, "sq_rel": 0.4, "rmse": 2.0, "rmse_log": math.log(1.2), "a1": 1.0, "a2": 1.0,
                "a3": 1.0}
    assert rows.shape == (1, len(METRIC_NAMES))
    assert dict(zip(METRIC_NAMES, rows[0], strict=True)) == pytest.approx(expected, rel=1e-6)
    # median scaling (the protocol's default) removes a global scale error entirely
    scaled = score_depth(torch.full((1, 1, 2, 4), 12.0), [sample(0, 10.0)], get_protocol("ddad"))
    assert scaled[0, :4] == pytest.approx([0, 0, 0, 0], abs=1e-6) and scaled[0, 4] == 1.0


def test_score_depth_scores_each_image_against_its_own_gt():
    preds = torch.stack([torch.full((1, 4, 8), 12.0), torch.full((1, 4, 8), 5.0)])
    rows = score_depth(preds, [sample(0, 10.0), sample(1, 10.0)], NO_SCALING)
    assert rows[:, 2] == pytest.approx([2.0, 5.0])  # rmse per image
    assert rows[1, 4] == 0.0  # 10 / 5 = 2 > 1.25: not within delta < 1.25
    assert rows[1, 5] == 0.0 and rows[1, 6] == 0.0  # ratio 2 > 1.25^2 = 1.5625 and > 1.25^3 = 1.953125
    with pytest.raises(ValueError, match="sample s7 has no GT depth"):
        score_depth(preds[:1], [sample(7, None)], NO_SCALING)


def test_an_image_without_valid_gt_is_a_nan_row_and_the_mean_skips_it():
    rows = score_depth(torch.full((2, 1, 4, 8), 12.0), [sample(0, 10.0), sample(1, 0.0)], NO_SCALING)
    assert np.isnan(rows[1]).all() and not np.isnan(rows[0]).any()
    means, n = mean_metrics([rows])
    assert n == 1 and means["rmse"] == pytest.approx(2.0)
    both, n2 = mean_metrics([rows[:1], score_depth(torch.full((1, 1, 4, 8), 5.0), [sample(2, 10.0)], NO_SCALING)])
    assert n2 == 2 and both["rmse"] == pytest.approx(3.5) and both["abs_rel"] == pytest.approx(0.35)
    assert mean_metrics([]) == ({}, 0)
    assert mean_metrics([rows[1:]]) == ({}, 0)  # no image with valid GT: no mean at all


def test_evaluate_depth_scores_the_first_limit_images_in_eval_mode_and_restores_the_modes():
    ds = Dataset([sample(0, 10.0), sample(1, 6.0), sample(2, 100.0)])
    model = ScaledDepth(12.0)
    model.train()
    out = evaluate_depth(model, ds, protocol="ddad", limit=2, batch_size=1)
    assert out["n_images"] == 2 and out["rmse"] == pytest.approx(0.0, abs=1e-5)  # median scaling
    model.modes_seen.clear()
    out = evaluate_depth(model, ds, limit=None, batch_size=2)
    assert out["n_images"] == 3
    assert model.modes_seen == [False, False] and model.training  # eval while predicting, train mode back
    assert evaluate_depth(model, ds, limit=10)["n_images"] == 3  # a limit beyond the split: the whole split
    # without median scaling the rmse is the mean of |12 - gt|: (2 + 6 + 88) / 3
    from robustbench_sfm.metrics import PROTOCOLS

    PROTOCOLS["test_no_scaling"] = NO_SCALING
    try:
        plain = evaluate_depth(model, ds, protocol="test_no_scaling", batch_size=2)
    finally:
        del PROTOCOLS["test_no_scaling"]
    assert plain["rmse"] == pytest.approx((2 + 6 + 88) / 3, rel=1e-6)
    assert plain["a1"] == pytest.approx(1 / 3)  # only 12 vs 10 is within 1.25


def test_evaluate_depth_restores_the_modes_even_when_the_model_fails():
    class Failing(ScaledDepth):
        def depth(self, x):
            raise RuntimeError("boom")

    model = Failing(1.0)
    model.train()
    with pytest.raises(RuntimeError, match="boom"):
        evaluate_depth(model, Dataset([sample(0, 10.0)]))
    assert model.training


def test_one_prediction_per_sample_and_the_protocol_s_resize_rule():
    with pytest.raises(ValueError):  # a model that returns fewer predictions than samples is not scored short
        score_depth(torch.full((2, 1, 4, 8), 12.0), [sample(0, 10.0)], NO_SCALING)
    from robustbench_sfm.metrics import resize_depth

    ramp = torch.linspace(5.0, 40.0, 4).view(1, 1, 1, 4).expand(1, 1, 2, 4).clone()
    for rule in ("disp_bilinear", "depth_bilinear_ac"):
        proto = NO_SCALING.with_(resize=rule)
        full = resize_depth(ramp, (4, 8), rule)[0, 0]
        rmse = score_depth(ramp, [sample(0, 10.0)], proto)[0, METRIC_NAMES.index("rmse")]
        assert rmse == pytest.approx(float(torch.sqrt(((full - 10.0) ** 2).mean())), rel=1e-5), rule
