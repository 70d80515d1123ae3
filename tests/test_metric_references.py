"""Pose, intrinsics and resize metrics against hand-computed values and
closed forms (trajectories whose errors are known by construction)."""
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from robustbench_sfm.metrics import (chain_relative_poses, five_frame_ate, intrinsics_errors, kitti_odometry_errors,
                                     pooled_odometry_errors, resize_depth)
from robustbench_sfm.metrics import depth as D
from robustbench_sfm.metrics import pose as P


def straight(n, step=1.0, axis=2):
    """Camera-to-world poses moving `step` m per frame along one axis."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, axis, 3] = step * np.arange(n)
    return poses


def devkit_segments(n, step=1.0):
    """Lengths of the segments of a straight n-frame trajectory: a start every
    10 frames, each length L counted if a later frame lies beyond L metres
    (written from the devkit's rule)."""
    return [length for length in (100, 200, 300, 400, 500, 600, 700, 800)
            for first in range(0, n, 10) if (n - 1) * step > first * step + length]


def scale_t_err(n, scale):
    """t_err (%) of a straight trajectory predicted `scale` times too long: a
    segment of nominal length L ends at the first frame beyond L (L + 1 m
    here), so its error is (scale - 1)(L + 1) / L."""
    errs = [(scale - 1) * (L + 1) / L for L in devkit_segments(n)]
    return 100 * np.mean(errs), errs


def test_intrinsics_errors_by_hand():
    gt = torch.tensor([[100.0, 0, 50], [0, 80, 40], [0, 0, 1]])
    pred = torch.tensor([[[110.0, 0, 45], [0, 80, 44], [0, 0, 1]], [[90.0, 0, 50], [0, 88, 40], [0, 0, 1]]])
    e = intrinsics_errors(gt, pred)  # one GT K for the whole batch
    expected = {"fx_err": 0.0, "fx_abs_err": 10.0, "cx_err": -5.0, "cx_abs_err": 5.0,
                "fy_err": 5.0, "fy_abs_err": 5.0, "cy_err": 5.0, "cy_abs_err": 5.0}
    assert e.keys() == expected.keys()
    for k, v in expected.items():
        assert math.isclose(e[k], v, abs_tol=1e-9), k
    assert intrinsics_errors(np.stack([gt.numpy()] * 2), pred.numpy()) == e
    with pytest.raises(ValueError, match="2 matrices but pred_K has 3"):
        intrinsics_errors(np.stack([gt.numpy()] * 2), np.stack([gt.numpy()] * 3))


def test_a_scaled_trajectory_has_the_scale_error_on_every_segment():
    gt = straight(420)
    pred = straight(420, step=1.1)
    res = kitti_odometry_errors(gt, pred)
    assert res["segments"] == len(devkit_segments(420)) > 0
    assert math.isclose(res["t_err"], scale_t_err(420, 1.1)[0], rel_tol=1e-9) and abs(res["r_err"]) < 1e-9
    for mode in ("scale", "7dof"):  # alignment removes a pure scale error
        assert kitti_odometry_errors(gt, pred, alignment=mode)["t_err"] < 1e-6
    # the segment rows: (first, r/len, t/len, len, speed at 10 fps)
    seg = P.odometry_segment_errors(gt, pred)
    assert seg.shape == (res["segments"], 5)
    first = seg[(seg[:, 0] == 0) & (seg[:, 3] == 100)][0]
    # first frame 0, length 100: the last frame is 101 (the first beyond 100 m), 102 frames at 0.1 s
    assert np.allclose(first, [0, 0, 0.101, 100, 100 / (0.1 * 102)])


def test_pooling_weights_each_trajectory_by_its_segments():
    a, b = (straight(500), straight(500, 1.1)), (straight(300), straight(300, 1.2))
    errs = scale_t_err(500, 1.1)[1] + scale_t_err(300, 1.2)[1]
    res = pooled_odometry_errors([a, b, (straight(50), straight(50))], alignment="none")  # 50 frames: no segment
    assert res["segments"] == len(errs)
    assert math.isclose(res["t_err"], 100 * np.mean(errs), rel_tol=1e-9)  # every segment counts once
    assert math.isnan(pooled_odometry_errors([(straight(50), straight(50))])["t_err"])


def test_a_constant_heading_error_gives_its_rotation_error():
    # pred turns by 1 degree about y over its first frame pair only: every later segment is rotated
    gt = straight(300)
    pred = gt.copy()
    R = Rotation.from_euler("y", 0.5, degrees=True).as_matrix()
    for i in range(150, 300):
        pred[i, :3, :3] = R
    seg = P.odometry_segment_errors(gt, pred)
    crossing = seg[(seg[:, 0] < 150) & (seg[:, 0] + seg[:, 3] + 1 > 150)]
    assert np.allclose(crossing[:, 1] * crossing[:, 3], math.radians(0.5), atol=1e-9)  # r/len x len


def test_scale_and_7dof_alignment_recover_a_similarity():
    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (20, 1, 1))
    gt[:, :3, 3] = np.cumsum(rng.normal(size=(20, 3)), axis=0)
    half = gt.copy()
    half[:, :3, 3] /= 2
    assert np.allclose(P.align_trajectory(gt, half, "scale")[:, :3, 3], gt[:, :3, 3])
    assert P.align_trajectory(gt, half, "none") is half
    R = Rotation.from_rotvec([0.1, -0.4, 0.3]).as_matrix()
    sim = gt.copy()
    sim[:, :3, 3] = 0.7 * gt[:, :3, 3] @ R.T + np.array([3.0, -1.0, 2.0])
    sim[:, :3, :3] = R @ gt[:, :3, :3]
    out = P.align_trajectory(gt, sim, "7dof")
    assert np.allclose(out[:, :3, 3], gt[:, :3, 3], atol=1e-9)
    assert np.allclose(out[:, :3, :3], gt[:, :3, :3], atol=1e-9)
    with pytest.raises(ValueError, match="alignment"):
        P.align_trajectory(gt, gt, "affine")


def test_five_frame_ate_by_hand():
    gt = straight(3, axis=0)  # x = 0, 1, 2: each relative pose translates points by -1 in x
    rel = np.tile(np.eye(4), (2, 1, 1))
    rel[0, 0, 3] = -1.0
    rel[1, 1, 3] = -1.0  # the second step goes sideways in y instead
    # start 0: gt (0, -1x, -2x), pred (0, -1x, -1x-1y): s = 3 / 3 = 1, residual |(1, -1, 0)| / 3 points
    # start 1: gt (0, -1x), pred (0, -1y): s = 0, residual |(1, 0, 0)| / 2 points
    res = five_frame_ate(gt, rel)
    a, b = math.sqrt(2) / 3, 1 / 2
    assert math.isclose(res["ate"], (a + b) / 2, rel_tol=1e-12)
    assert math.isclose(res["ate_std"], abs(a - b) / 2, rel_tol=1e-12)
    perfect = np.linalg.inv(gt[1:]) @ gt[:-1]
    assert five_frame_ate(gt, perfect)["ate"] < 1e-12
    assert five_frame_ate(gt, 3 * perfect - 2 * np.eye(4))["ate"] < 1e-12  # translations x3: scale-aligned
    with pytest.raises(ValueError, match="3 GT poses need 2 relative poses"):
        five_frame_ate(gt, rel[:1])


def test_chaining_relative_poses_and_pose_array_shapes():
    rel = np.tile(np.eye(4), (2, 1, 1))
    rel[:, 2, 3] = -1.5  # points move 1.5 m closer: the camera moves 1.5 m forward
    traj = chain_relative_poses(rel)
    assert np.allclose(traj[:, 2, 3], [0, 1.5, 3.0]) and np.allclose(traj[0], np.eye(4))
    rows = np.arange(24, dtype=float).reshape(2, 12)
    p = P.as_pose_array(rows)
    assert p.shape == (2, 4, 4) and np.array_equal(p[:, :3].reshape(2, 12), rows)
    assert np.array_equal(p[:, 3], [[0, 0, 0, 1.0]] * 2)
    assert np.array_equal(P.as_pose_array(torch.tensor(rows).reshape(2, 3, 4)), p)
    with pytest.raises(ValueError, match="got shape"):
        P.as_pose_array(np.zeros((2, 5)))
    assert math.isclose(P._rotation_error(Rotation.from_rotvec([0, 0, 0.3]).as_matrix()), 0.3, rel_tol=1e-9)


def test_resize_modes_by_hand():
    d = np.array([[1.0, 4.0]])
    # disp_bilinear to 1x4: inverse depth (1, 0.25) resized with half-pixel centres
    disp = np.array([1.0, 1 - 0.75 * 0.25, 0.25 + 0.75 * 0.25, 0.25])
    assert np.allclose(resize_depth(d, (1, 4)), 1 / disp)
    # depth_bilinear_ac: the ends stay, the inside is linear in depth
    assert np.allclose(resize_depth(d, (1, 4), "depth_bilinear_ac"), [1.0, 2.0, 3.0, 4.0])
    assert np.allclose(resize_depth(d, (1, 4), "nearest"), [1.0, 1.0, 4.0, 4.0])
    t = resize_depth(torch.tensor(d).reshape(1, 1, 1, 2), (1, 4))
    assert torch.is_tensor(t) and t.shape == (1, 1, 1, 4)
    with pytest.raises(ValueError, match="resize mode"):
        resize_depth(d, (1, 4), "cubic")


def test_protocols_apply_their_own_arguments():
    kitti, mt = D.get_protocol("kitti_eigen"), D.get_protocol("kitti_eigen_mt")
    assert mt.resize == "depth_bilinear_ac" and kitti.resize == "disp_bilinear"
    gt = np.full((1, 20, 40), 10.0)
    gt[0, :, :20] = 90.0  # beyond 80 m: not valid GT
    pred = np.full_like(gt, 10.0)
    pred[0, :, :20] = 1.0
    assert kitti.with_(crop=None).evaluate(gt, pred)["abs_rel"] == 0.0  # only the valid half counts
    assert kitti.with_(crop=None).valid_mask(gt[0]).sum() == 20 * 20
    assert D.get_protocol("ddad").with_(crop=None).evaluate(gt, pred)["abs_rel"] > 0.4  # 200 m: all valid
    rows = kitti.with_(crop=None).per_image(np.concatenate([gt, gt]), np.concatenate([pred, 2 * pred]))
    assert rows.shape == (2, 7) and np.allclose(rows[:, 0], 0.0)  # median scaling per image
    with pytest.raises(Exception, match="unknown depth protocol"):
        D.get_protocol("kitty")
