"""Pose and intrinsics under every perturbation: trajectories chained from
consecutive pairs, how corruptions and attacks apply to them, the 5-frame
ATE, and K errors on every card of a learned-K model."""
import math

import numpy as np
import pytest
import torch

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness.runner import benchmark
from robustbench_sfm.measure.trajectory import TrajectoryTally
from robustbench_sfm.metrics import five_frame_ate, kitti_odometry_errors, pooled_odometry_errors
from robustbench_sfm.suites import CLEAN, PGD_PARAMS, Perturbation, Suite


def straight_drive(n, step=1.0, yaw_per_frame=0.0):
    """Camera-to-world poses driving forward (+z) with a constant yaw rate."""
    poses, pose = [], np.eye(4)
    for _ in range(n):
        poses.append(pose.copy())
        c, s = math.cos(yaw_per_frame), math.sin(yaw_per_frame)
        step_T = np.eye(4)
        step_T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        step_T[2, 3] = step
        pose = pose @ step_T
    return np.stack(poses)


def relatives(poses):
    """T_{t+1 <- t} = G_{t+1}^-1 G_t."""
    return np.linalg.inv(poses[1:]) @ poses[:-1]


# ------------------------------------------------------------------ metrics against hand facts
def test_five_frame_ate_is_zero_for_a_perfect_or_scaled_prediction_and_grows_with_error():
    gt = straight_drive(20, yaw_per_frame=0.01)
    rel = relatives(gt)
    assert five_frame_ate(gt, rel)["ate"] == pytest.approx(0.0, abs=1e-12)
    scaled = rel.copy()
    scaled[:, :3, 3] *= 0.3  # monocular scale: aligned away
    assert five_frame_ate(gt, scaled)["ate"] == pytest.approx(0.0, abs=1e-12)
    bad = rel.copy()
    bad[:, 0, 3] += 0.1  # sideways drift per frame
    worse = rel.copy()
    worse[:, 0, 3] += 0.3
    assert 0 < five_frame_ate(gt, bad)["ate"] < five_frame_ate(gt, worse)["ate"]


def test_five_frame_ate_by_hand_on_two_frames():
    gt = straight_drive(2, step=1.0)
    pred = relatives(gt).copy()
    pred[0, 0, 3] = 1.0  # predicted: x moves by 1 as well as z (T_{1<-0} translation is -z)
    # snippet points: gt (0,0,0), (0,0,1); pred (0,0,0), (-1,0,1) -> s = 1/2,
    # e = (-0.5, 0, -0.5) at the second point: sqrt(0.5) / 2 points
    assert five_frame_ate(gt, pred)["ate"] == pytest.approx(math.sqrt(0.5) / 2)


def test_pooled_errors_weigh_segments_as_the_devkit_pools_them():
    gt_a, gt_b = straight_drive(150, step=1.0, yaw_per_frame=0.002), straight_drive(250, step=1.0)
    drift = np.eye(4)
    drift[:3, :3] = [[math.cos(0.003), 0, math.sin(0.003)], [0, 1, 0], [-math.sin(0.003), 0, math.cos(0.003)]]
    pred_a = np.stack([g @ np.linalg.matrix_power(drift, i) for i, g in enumerate(gt_a)])
    a = kitti_odometry_errors(gt_a, pred_a, alignment="scale")
    b = kitti_odometry_errors(gt_b, gt_b, alignment="scale")
    pooled = pooled_odometry_errors([(gt_a, pred_a), (gt_b, gt_b)])
    assert pooled["segments"] == a["segments"] + b["segments"]
    assert pooled["t_err"] == pytest.approx(
        (a["t_err"] * a["segments"] + b["t_err"] * b["segments"]) / pooled["segments"])


class DriftingPose(rb.ModelAdapter):
    """Pose = the GT step (1 m forward) plus a yaw drift per frame; depth constant."""

    name = "drifting"
    input_size = (96, 320)

    def __init__(self, drift):
        self.drift = drift

    def depth(self, images):
        return 10.0 + 0.0 * images[:, :1]

    def pose(self, target, source):
        c, s = math.cos(self.drift), math.sin(self.drift)
        T = torch.eye(4).repeat(len(target), 1, 1)
        T[:, :3, :3] = torch.tensor([[c, 0, s], [0, 1, 0], [-s, 0, c]])
        T[:, 2, 3] = -1.0
        return T


class _S:
    def __init__(self, seq, frame, pose):
        self.sequence, self.frame, self.pose_gt, self.id = seq, frame, torch.from_numpy(pose), f"x/{seq}/{frame}"


def test_trajectory_error_grows_with_drift():
    gt = straight_drive(260, step=1.0)
    samples = [_S("s", i, g) for i, g in enumerate(gt)]
    imgs = torch.zeros(len(samples), 3, 8, 8)
    errs = []
    for drift in (0.0, 0.002, 0.01):
        tally = TrajectoryTally(DriftingPose(drift), "clean")
        for i in range(0, len(samples), 7):  # batches of 7: pairs across batch boundaries count too
            tally.add(samples[i : i + 7], imgs[i : i + 7], imgs[i : i + 7])
        m = tally.metrics()
        assert m["info"]["pairs"] == len(gt) - 1 and m["info"]["alignment"] == "scale"
        errs.append((m["metrics"]["t_err"], m["metrics"]["r_err"]))
    assert errs[0][0] == pytest.approx(0.0, abs=1e-6) and errs[0][1] == pytest.approx(0.0, abs=1e-6)
    assert errs[0][0] < errs[1][0] < errs[2][0] and errs[1][1] < errs[2][1]


class RecordingPose(DriftingPose):
    def __init__(self):
        super().__init__(0.0)
        self.pairs = []

    def pose(self, target, source):
        self.pairs += list(zip(target.clone(), source.clone(), strict=True))
        return super().pose(target, source)


@pytest.mark.parametrize("kind", ["corruption", "attack"])
def test_how_a_perturbation_applies_to_a_trajectory(kind):
    gt = straight_drive(5)
    samples = [_S("s", i, g) for i, g in enumerate(gt)]
    clean = torch.rand(5, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    perturbed = (clean + 0.5).clamp(0, 1)
    model = RecordingPose()
    tally = TrajectoryTally(model, kind)
    tally.add(samples[:2], perturbed[:2], clean[:2])
    tally.add(samples[2:], perturbed[2:], clean[2:])
    assert len(model.pairs) == 4
    for t, (target, source) in enumerate(model.pairs):
        assert torch.equal(target, perturbed[t])  # the target of every pair is perturbed
        # a corruption: the neighbour is the same corrupted frame it is as a target; an attack: clean
        assert torch.equal(source, perturbed[t + 1] if kind == "corruption" else clean[t + 1])


def test_a_gap_in_a_sequence_starts_a_new_trajectory():
    gt = straight_drive(6)
    samples = [_S("s", i, g) for i, g in enumerate(gt) if i != 3]
    imgs = torch.zeros(5, 3, 8, 8)
    tally = TrajectoryTally(DriftingPose(0.0), "clean")
    tally.add(samples, imgs, imgs)
    info = tally.metrics()["info"]
    assert info["trajectories"] == 2 and info["pairs"] == 3


# ------------------------------------------------------------------ through the runner
class ForwardPose(DriftingPose):
    def __init__(self):
        super().__init__(0.0)


def test_odom_split_cards_carry_pose_errors_for_every_perturbation(tmp_path):
    suite = Suite("t", "1", "t", (CLEAN, Perturbation("corruption", "fog", 5.0)))
    df = benchmark(ForwardPose(), suite, "synthetic", split="odom", limit=12, results=str(tmp_path), progress=False)
    assert set(df["perturbation"]) == {"clean", "fog"}
    assert df["ate"].notna().all() and "t_err" in df  # t_err: NaN below 100 m, as the devkit has no segment
    for card in R.load_cards_list(tmp_path):
        assert card["pose"]["pairs"] == 11 and card["pose"]["alignment"] == "scale"
        assert card["protocol"]["version"].endswith(";pose:scale")
    with pytest.raises(InputError, match="no consecutive frames"):
        benchmark(ForwardPose(), suite, "synthetic", split="test", limit=2, alignment="7dof", results=str(tmp_path))


def test_alignment_7dof_is_selectable_and_recorded(tmp_path):
    df = benchmark(ForwardPose(), Suite("t", "1", "t", (CLEAN,)), "synthetic", split="odom", limit=6,
                   alignment="7dof", results=str(tmp_path), progress=False)
    assert R.load_cards_list(tmp_path)[0]["pose"]["alignment"] == "7dof" and len(df) == 1


def test_attack_on_a_trajectory_keeps_the_neighbour_clean(tmp_path):
    suite = Suite("t", "1", "t", (CLEAN, Perturbation("attack", "pgd", 1.0, PGD_PARAMS)))
    df = benchmark(rb.create_model("monodepth2", size="demo"), suite, "synthetic", split="odom", limit=4,
                   results=str(tmp_path), progress=False, checkpoint=None)
    card = [c for c in R.load_cards_list(tmp_path) if c["perturbation"]["kind"] == "attack"][0]
    assert card["pose"]["perturbation_applies_to"].startswith("the target of each pair")
    assert df["ate"].notna().all()


def test_learned_k_errors_on_every_card(tmp_path):
    path = rb.create_model("cc_k").save(tmp_path / "cck.safetensors")
    suite = Suite("t", "1", "t", (CLEAN, Perturbation("corruption", "gaussian_noise", 5.0)))
    df = benchmark("cc_k", suite, checkpoint=str(path), limit=2, results=str(tmp_path / "r"), progress=False)
    assert df[["fx_err", "cx_err", "fy_err", "cy_err"]].notna().all().all()
    clean, noisy = df.set_index("perturbation").loc["clean"], df.set_index("perturbation").loc["gaussian_noise"]
    assert clean["fx_err"] != noisy["fx_err"]  # K was predicted from the corrupted frames
    # an independent fact: the K error is the % difference of the model's K from the dataset's
    from robustbench_sfm.data.sample import resize_sample
    from robustbench_sfm.data.spec import open_dataset

    model = rb.create_model("cc_k", checkpoint=str(path))
    ds = open_dataset("synthetic", "test", size=(96, 320))
    s = [resize_sample(ds[i], (96, 320)) for i in range(2)]
    with torch.no_grad():
        K = model.intrinsics(torch.stack([x.image for x in s]), torch.stack([x.context[1] for x in s]))
    fx = [100 * (K[i, 0, 0] - x.K[0, 0]) / x.K[0, 0] for i, x in enumerate(s)]
    assert clean["fx_err"] == pytest.approx(float(np.mean(fx)), rel=1e-5)
