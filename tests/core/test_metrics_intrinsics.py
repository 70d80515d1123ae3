import numpy as np
import pytest

from robustbench_sfm.metrics import intrinsics_errors


def test_percentage_errors():
    gt = np.array([[100.0, 0, 50], [0, 200, 40], [0, 0, 1]])
    pred = np.array([[110.0, 0, 45], [0, 190, 40], [0, 0, 1]])
    e = intrinsics_errors(gt, pred[None])
    assert e["fx_err"] == pytest.approx(10.0)
    assert e["cx_err"] == pytest.approx(-10.0)
    assert e["fy_err"] == pytest.approx(-5.0)
    assert e["cy_err"] == pytest.approx(0.0)
    assert e["cx_abs_err"] == pytest.approx(10.0)
