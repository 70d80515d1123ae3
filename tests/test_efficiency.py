"""The efficiency suite: parameters and MACs against hand counts, timings
positive and finite, energy null with a reason where no counter exists."""
import math

import torch

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.measure import efficiency
from robustbench_sfm.models.sfm import count_parameters


class OneConv(rb.ModelAdapter):
    name = "one_conv"
    input_size = (16, 32)

    def __init__(self):
        self.conv = torch.nn.Conv2d(3, 8, 3, padding=1, bias=False)

    def depth(self, images):
        return 1.0 + self.conv(images).abs().mean(1, keepdim=True)

    def modules(self):
        return [self.conv]


def test_macs_and_params_match_hand_counts():
    metrics, details = efficiency.measure(OneConv(), min_seconds=0.01, warmup=1, batch=2, energy_frames=2)
    assert metrics["macs_depth"] == 8 * 3 * 3 * 3 * 16 * 32  # out x in x k x k x H x W
    assert metrics["params_depth"] == 8 * 3 * 3 * 3
    assert "fps_pose_b1" not in metrics  # a depth-only model has no pose network to time
    for key in ("fps_depth_b1", "fps_depth_b2", "peak_memory_mb"):
        assert metrics[key] > 0 and math.isfinite(metrics[key])
    assert details["threads"] == torch.get_num_threads() and details["depth_b2"]["batch"] == 2
    assert metrics["j_per_frame_depth"] is None and details["depth_energy"]["reason"]


def test_bundled_model_counts_follow_its_config():
    model = rb.create_model("tt_deit_k")
    metrics, details = efficiency.measure(model, min_seconds=0.01, warmup=1, batch=2, energy_frames=2)
    counts = count_parameters(model.config())
    assert metrics["params_depth"] == counts["depth"] and metrics["params_pose"] == counts["pose"]
    assert metrics["macs_pose"] > 0 and metrics["fps_pose_b2"] > 0


def test_efficiency_suite_writes_one_card_on_the_embedded_default(tmp_path):
    assert main(["run", "--model", "monodepth2", "--suite", "efficiency", "--results", str(tmp_path), "--quiet"]) == 0
    (card,) = R.load_cards_list(tmp_path)
    assert card["perturbation"]["kind"] == "efficiency" and card["efficiency"]["throughput_batch"] == 8
    assert card["metrics"]["fps_depth_b1"] > 0 and card["metrics"]["fps_pose_b8"] > 0
    assert card["energy"]["joules"] is None and card["energy"]["reason"]
