"""KITTI devkit t_err / r_err on constructed trajectories."""
import math

import numpy as np
import pytest

from robustbench_sfm.metrics import chain_relative_poses, kitti_odometry_errors, odometry_segment_errors


def straight(n, step):
    p = np.tile(np.eye(4), (n, 1, 1))
    p[:, 2, 3] = np.arange(n) * step  # drive along +z (camera forward)
    return p


def test_perfect_trajectory_scores_zero():
    gt = straight(300, 1.0)
    m = kitti_odometry_errors(gt, gt)
    assert m["t_err"] == pytest.approx(0.0, abs=1e-9) and m["r_err"] == pytest.approx(0.0, abs=1e-9)
    assert m["segments"] > 0


def test_scale_error_gives_its_percentage_and_scale_alignment_removes_it():
    gt = straight(300, 1.0)
    pred = straight(300, 1.1)  # 10 % too long everywhere
    # the devkit divides by the nominal length, but a segment spans last-first
    # metres (101 for 100 m, 201 for 200 m): 20 segments of 100 m, 10 of 200 m
    expected = 100 * (20 * 0.1 * 101 / 100 + 10 * 0.1 * 201 / 200) / 30
    assert kitti_odometry_errors(gt, pred)["t_err"] == pytest.approx(expected, rel=1e-9)
    assert kitti_odometry_errors(gt, pred, alignment="scale")["t_err"] == pytest.approx(0.0, abs=1e-9)
    assert kitti_odometry_errors(gt, pred, alignment="7dof")["t_err"] == pytest.approx(0.0, abs=1e-6)


def test_segments_follow_devkit_rule():
    gt = straight(300, 1.0)  # 299 m long
    seg = odometry_segment_errors(gt, gt)
    # lengths 100 and 200 fit; a start needs dist[last] > dist[first] + len (strict)
    starts_100 = seg[seg[:, 3] == 100][:, 0]
    starts_200 = seg[seg[:, 3] == 200][:, 0]
    assert starts_100.max() == 190 and 0 in starts_100  # 190 + 101 = 291 < 300
    assert starts_200.max() == 90
    assert set(seg[:, 3]) == {100, 200}
    # speed = len / (0.1 * n_frames): 100 m over 102 frames
    row = seg[(seg[:, 0] == 0) & (seg[:, 3] == 100)][0]
    assert row[4] == pytest.approx(100 / (0.1 * 102))


def test_rotation_error_per_length():
    gt = straight(200, 1.0)
    pred = gt.copy()
    # constant small yaw offset for frames >= 50 changes relative rotation of segments crossing 50
    a = 0.01
    rot = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    pred[50:, :3, :3] = rot
    seg = odometry_segment_errors(gt, pred)
    row = seg[(seg[:, 0] == 0) & (seg[:, 3] == 100)][0]
    assert row[1] == pytest.approx(a / 100)  # rad per metre
    row = seg[(seg[:, 0] == 60) & (seg[:, 3] == 100)][0]
    assert row[1] == pytest.approx(0.0, abs=1e-12)


def test_short_trajectory_is_nan_not_zero():
    gt = straight(50, 1.0)
    m = kitti_odometry_errors(gt, gt)
    assert math.isnan(m["t_err"]) and m["segments"] == 0


def test_accepts_kitti_text_rows_and_checks_lengths():
    gt = straight(150, 1.0)
    rows = gt[:, :3, :].reshape(-1, 12)
    assert kitti_odometry_errors(rows, gt)["t_err"] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ValueError, match="150 poses but pred_poses has 149"):
        kitti_odometry_errors(gt, gt[:-1])


def test_chaining_relative_poses_recovers_trajectory():
    gt = straight(20, 0.7)
    gt[:, 0, 3] = np.sin(np.arange(20))
    # relative T_{t+1<-t} = inv(P_{t+1}) P_t maps points of frame t into frame t+1
    rel = np.stack([np.linalg.inv(gt[i + 1]) @ gt[i] for i in range(19)])
    assert np.allclose(chain_relative_poses(rel), gt)
