"""The guide's demo-quality claim (docs/GUIDE.md, Training): the demo checkpoints learned depth on the
synthetic world (abs rel 0.22-0.30 on its test split, against 0.50 for a
constant depth, median-scaled). Slow: a missing demo checkpoint is trained
first (minutes on 2 cores); RBSFM_CACHE_FOR_TESTS reuses a filled cache."""
import numpy as np
import pytest

from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.harness.runner import benchmark
from robustbench_sfm.measure.depth_scoring import protocol_of
from robustbench_sfm.registry import create_model

pytestmark = pytest.mark.slow


def constant_depth_abs_rel(size) -> float:
    """Abs rel of predicting one depth everywhere (median scaling picks the
    constant), computed here from the GT alone."""
    data = open_dataset("synthetic", "test", size=size)
    gts = np.stack([data[i].depth_gt.numpy()[0] for i in range(len(data))])
    return protocol_of(data).evaluate(gts, np.ones_like(gts))["abs_rel"]


@pytest.mark.parametrize("model, claimed", [("monodepth2", 0.221), ("tt_pvt", 0.255)])
def test_demo_checkpoints_learned_depth(model, claimed, tmp_path):
    df = benchmark(model, "clean", results=str(tmp_path), progress=False)
    row = df.iloc[0]
    constant = constant_depth_abs_rel(tuple(create_model(model).input_size))
    assert 0.45 < constant < 0.55  # the guide's 0.50
    assert row["abs_rel"] < 0.30 and row["abs_rel"] < 0.65 * constant
    assert abs(row["abs_rel"] - claimed) < 0.02  # the guide's figure, within retraining noise
    assert row["a1"] > 0.5
