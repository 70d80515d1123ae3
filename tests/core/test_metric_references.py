"""Pose, intrinsics and resize metrics against hand-computed values and
closed forms (trajectories whose errors are known by construction)."""
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from robustbench_sfm.metrics import (
    chain_relative_poses,
    five_frame_ate,
    intrinsics_errors,
    kitti_odometry_errors,
    pooled_odometry_errors,
    resize_depth,
)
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


def test_garg_crop_on_the_kitti_resolution_by_hand():
    m = D.garg_crop_mask((375, 1242))
    # rows 0.40810811 H .. 0.99189189 H, columns 0.03594771 W .. 0.96405229 W, truncated
    assert m.sum() == (371 - 153) * (1197 - 44)
    assert m[153, 44] and m[370, 1196] and not m[152, 44] and not m[371, 1196] and not m[200, 43]
    assert not m[200, 1197]


def test_depth_inputs_of_every_documented_shape_and_type():
    rng = np.random.default_rng(0)
    gt = rng.uniform(1, 50, size=(3, 8, 9))
    pred = gt * rng.uniform(0.8, 1.25, size=gt.shape)
    ref = D.per_image_depth_errors(gt, pred, crop=None)
    as_list = D.per_image_depth_errors(list(gt), [torch.tensor(p[None]) for p in pred], crop=None)
    assert np.array_equal(ref, as_list)
    four = torch.tensor(pred[:, None], dtype=torch.float32, requires_grad=True)  # a prediction straight off a net
    got = D.per_image_depth_errors(torch.tensor(gt[:, None], dtype=torch.float32), four, crop=None)
    f32 = D.per_image_depth_errors(gt.astype(np.float32).astype(np.float64), pred.astype(np.float32).astype(np.float64),
                                   crop=None)
    assert np.array_equal(got, f32)  # computed in float64 whatever the input type
    one = D.per_image_depth_errors(gt[:1], pred[:1], crop=None)
    assert np.array_equal(one, D.per_image_depth_errors(gt[0], pred[0], crop=None)) and one.shape == (1, 7)
    with pytest.raises(ValueError, match=r"pred\[1\]: expected HxW, 1xHxW, BxHxW or Bx1xHxW"):
        D.per_image_depth_errors(list(gt[:2]), [pred[0], pred[:2, None, None]], crop=None)
    with pytest.raises(ValueError, match="gt has 3 image"):
        D.per_image_depth_errors(gt, pred[:2], crop=None)


def test_thresholds_are_strict_as_in_monodepth2():
    # ratios of exactly 1.25, 1.25^2 and 1.25^3 (exact in binary) do not count as within the threshold
    gt = np.array([[4.0, 16.0, 64.0]])
    pred = np.array([[5.0, 25.0, 125.0]])
    m = D.depth_errors(gt[None], pred[None], crop=None, median_scaling=False, max_depth=1e3)
    assert (m["a1"], m["a2"], m["a3"]) == (0.0, 1 / 3, 2 / 3)


def test_validity_bounds_are_strict_and_clamps_follow_the_arguments():
    gt = np.array([[[1e-3, 80.0, 10.0, 20.0]]])
    pred = np.array([[[5.0, 5.0, 10.0, 20.0]]])
    kw = dict(crop=None, median_scaling=False)
    assert D.per_image_depth_errors(gt, pred, **kw)[0, 0] == 0.0  # gt == min_depth and gt == max_depth: not scored
    assert D.valid_gt_mask(gt[0], 1e-3, 80.0, None, None).tolist() == [[False, False, True, True]]
    assert D.valid_gt_mask(gt[0], 1e-3, 80.0, 90.0, None).tolist() == [[False, True, True, True]]  # gt_max wins
    g = np.array([[[10.0, 10.0]]])
    low = np.array([[[1e-4, 10.0]]])  # clamped up to min_depth (1e-3), or to pred_min
    assert math.isclose(D.depth_errors(g, low, **kw)["abs_rel"], (10 - 1e-3) / 10 / 2)
    assert math.isclose(D.depth_errors(g, low, pred_min=5.0, **kw)["abs_rel"], 0.25)
    high = np.array([[[100.0, 10.0]]])  # clamped down to max_depth (80), or to pred_max
    assert math.isclose(D.depth_errors(g, high, max_depth=1e3, pred_max=20.0, **kw)["abs_rel"], 0.5)
    assert math.isclose(D.depth_errors(g * 2, high, max_depth=50.0, **kw)["abs_rel"], (30 / 20 + 0.5) / 2)
    assert math.isclose(D.depth_errors(g, low, min_depth=2.0, **kw)["abs_rel"], 0.4)  # min_depth clamps too


def test_defaults_a_single_pixel_and_a_zero_median():
    rng = np.random.default_rng(1)
    gt = rng.uniform(1, 50, size=(2, 40, 60))
    pred = gt * rng.uniform(0.5, 2.0, size=gt.shape)
    assert np.array_equal(D.per_image_depth_errors(gt, pred),
                          D.per_image_depth_errors(gt, pred, crop="garg", scale=1.0))
    assert not np.array_equal(D.per_image_depth_errors(gt, pred), D.per_image_depth_errors(gt, pred, crop=None))
    kw = dict(crop=None, median_scaling=False)
    assert not np.array_equal(D.per_image_depth_errors(gt, pred, **kw),
                              D.per_image_depth_errors(gt, pred, scale=2.0, **kw))
    one = np.zeros((1, 3, 3))
    one[0, 1, 1] = 7.0  # one valid pixel: still median-scaled (to the GT), so no error
    assert D.per_image_depth_errors(one, np.full((1, 3, 3), 3.0), crop=None)[0, 0] == 0.0
    with pytest.raises(ValueError, match="image 1: median prediction is 0.0, cannot median-scale"):
        D.per_image_depth_errors(np.stack([gt[0], gt[1]]), np.stack([pred[0], np.zeros_like(pred[1])]), crop=None)
    with pytest.raises(ValueError, match=r"image 1: GT shape \(40, 60\) != prediction shape \(40, 59\)"):
        D.depth_errors([gt[0], gt[1]], [pred[0], pred[1][:, :-1]])
    for fn in (D.depth_errors, D.per_image_depth_errors):
        with pytest.raises(ValueError, match="^gt: expected"):
            fn(np.zeros((2, 2, 3, 3)), pred)
        with pytest.raises(ValueError, match="^pred: expected"):
            fn(gt, np.zeros((2, 2, 3, 3)))
    rows = np.array(D.per_image_depth_errors(np.zeros((3, 1, 5)) + 5, np.zeros((3, 1, 5)) + 5, crop=None))
    assert rows.shape == (3, 7)  # B x H x W with H = 1 is three images


def test_protocol_methods_pass_every_argument_on():
    kb = D.get_protocol("kitti_benchmark")
    assert (kb.gt_max, kb.pred_min, kb.crop, kb.min_depth) == (np.inf, 1e-3, None, 1e-3)
    rng = np.random.default_rng(2)
    gt = rng.uniform(1, 150, size=(2, 30, 40))  # beyond 80 m counts: gt_max is inf
    pred = gt * rng.uniform(0.7, 1.4, size=gt.shape)
    ref = D.depth_errors(gt, pred, **kb.metric_kwargs())
    assert kb.evaluate(gt, pred) == ref
    assert kb.evaluate(gt, pred, pooled=True) == D.depth_errors(gt, pred, pooled=True, **kb.metric_kwargs()) != ref
    nomed = kb.with_(median_scaling=False)
    assert nomed.evaluate(gt, pred, scale=2.0) == D.depth_errors(gt, pred, scale=2.0, **nomed.metric_kwargs())
    assert np.array_equal(nomed.per_image(gt, pred, scale=2.0),
                          D.per_image_depth_errors(gt, pred, scale=2.0, **nomed.metric_kwargs()))
    assert not np.array_equal(nomed.per_image(gt, pred, scale=2.0), nomed.per_image(gt, pred))
    assert kb.valid_mask(gt[0]).all() and not D.get_protocol("kitti_eigen").valid_mask(gt[0]).all()
    eigen = D.get_protocol("kitti_eigen")
    assert np.array_equal(eigen.valid_mask(np.full((375, 1242), 10.0)), D.garg_crop_mask((375, 1242)))


def test_resize_keeps_the_input_type_in_float32():
    d = np.array([[1.0, 4.0]])
    out = resize_depth(d, (2, 4))
    assert isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == (2, 4)
    t = resize_depth(torch.tensor(d, dtype=torch.float64), (2, 4), "nearest")
    assert torch.is_tensor(t) and t.dtype == torch.float32 and t.shape == (2, 4)


def yawed(n, theta, start=1):
    """A straight trajectory whose poses from `start` on are turned by theta about y (translations unchanged)."""
    pred = straight(n)
    pred[start:, :3, :3] = Rotation.from_euler("y", theta).as_matrix()
    return pred


def test_rotation_error_in_degrees_per_100_m_by_construction():
    n, theta = 260, 0.01
    gt, pred = straight(n), yawed(n, theta)
    res = kitti_odometry_errors(gt, pred)
    # only segments starting at frame 0 see the turn (later ones start and end turned): theta / L each
    segs = [(first, L) for L in (100, 200, 300, 400, 500, 600, 700, 800) for first in range(0, n, 10)
            if n - 1 > first + L]
    expected = 100 * 180 / math.pi * np.mean([theta / L if first == 0 else 0.0 for first, L in segs])
    assert res["segments"] == len(segs) and math.isclose(res["r_err"], expected, rel_tol=1e-6)
    assert set(res) == {"t_err", "r_err", "segments", "alignment"} and res["alignment"] == "none"
    pooled = pooled_odometry_errors([(gt, pred), (straight(300), straight(300, 1.1))], alignment="none")
    n1, n2 = len(segs), len(devkit_segments(300))
    assert math.isclose(pooled["r_err"], expected * n1 / (n1 + n2), rel_tol=1e-6)
    assert math.isclose(pooled_odometry_errors([(gt, pred)] * 2, alignment="none")["r_err"], expected, rel_tol=1e-6)
    # scale alignment reaches the devkit call: scaled trajectories then have no error
    assert pooled_odometry_errors([(straight(300), straight(300, 1.1))])["t_err"] < 1e-6
    empty = pooled_odometry_errors([])
    assert set(empty) == {"t_err", "r_err", "segments"} and empty["segments"] == 0 and math.isnan(empty["r_err"])


def test_one_segment_and_none_and_the_speed_column():
    one = kitti_odometry_errors(straight(102), straight(102, 1.1))
    assert one["segments"] == 1 and math.isfinite(one["t_err"])
    none = kitti_odometry_errors(straight(50), straight(50))
    assert set(none) == {"t_err", "r_err", "segments", "alignment"} and none["segments"] == 0
    assert math.isnan(none["r_err"]) and none["alignment"] == "none"
    seg = P.odometry_segment_errors(straight(300), straight(300))
    row = seg[(seg[:, 0] == 10) & (seg[:, 3] == 200)][0]
    assert math.isclose(row[4], 200 / (0.1 * (211 - 10 + 1)))  # last frame 211: speed over 202 frames


def test_rotation_error_clamps_round_off_beyond_the_acos_domain():
    assert P._rotation_error(np.eye(4) * (1 + 1e-12)) == 0.0
    flip = np.diag([-1.0, -1.0, 1.0, 1.0]) * (1 + 1e-12)
    assert math.isclose(P._rotation_error(flip), math.pi)


def test_alignment_edge_cases():
    gt = np.tile(np.eye(4), (5, 1, 1))
    gt[:, :3, 3] = 0.05 * np.arange(15).reshape(5, 3)  # a short trajectory: sum of squares below 1
    small = gt.copy()
    small[:, :3, 3] *= 0.5
    out = P.align_trajectory(gt, small, "scale")
    assert np.allclose(out[:, :3, 3], gt[:, :3, 3]) and np.array_equal(out[:, 3], np.tile([0, 0, 0, 1.0], (5, 1)))
    assert np.allclose(P.align_trajectory(gt, small, "7dof")[:, :3, 3], gt[:, :3, 3])
    still = np.tile(np.eye(4), (5, 1, 1))  # a prediction that never moves: nothing to scale
    assert np.array_equal(P.align_trajectory(gt, still, "scale"), still)
    fixed = P.align_trajectory(gt, still, "7dof")
    assert np.isfinite(fixed).all()
    # a mirrored prediction: the best rotation (not a reflection) is used
    rng = np.random.default_rng(3)
    walk = np.tile(np.eye(4), (30, 1, 1))
    walk[:, :3, 3] = np.cumsum(rng.normal(size=(30, 3)), axis=0)
    mirror = walk.copy()
    mirror[:, 0, 3] *= -1
    out = P.align_trajectory(walk, mirror, "7dof")
    R = out[0, :3, :3] @ np.linalg.inv(mirror[0, :3, :3])
    assert math.isclose(np.linalg.det(R), 1.0, rel_tol=1e-9) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)


def test_five_frame_ate_on_longer_and_still_predictions():
    gt = np.tile(np.eye(4), (9, 1, 1))
    gt[:, :3, 3] = np.cumsum(np.random.default_rng(4).normal(size=(9, 3)), axis=0)
    perfect = np.linalg.inv(gt[1:]) @ gt[:-1]
    assert five_frame_ate(gt, perfect)["ate"] < 1e-12  # full five-point snippets
    line = straight(3, axis=0)
    still = five_frame_ate(line, np.tile(np.eye(4), (2, 1, 1)))  # no motion predicted: scale 1, error |gt|
    assert math.isclose(still["ate"], (math.sqrt(5) / 3 + 1 / 2) / 2, rel_tol=1e-12)
    empty = five_frame_ate(line[:1], np.zeros((0, 4, 4)))
    assert set(empty) == {"ate", "ate_std"} and math.isnan(empty["ate"]) and math.isnan(empty["ate_std"])


def test_pose_and_k_inputs_straight_off_a_network():
    rows = torch.tensor(straight(4)[:, :3].reshape(4, 12), dtype=torch.float32, requires_grad=True)
    p = P.as_pose_array(rows)
    assert p.dtype == np.float64 and np.array_equal(p, straight(4))
    with pytest.raises(ValueError, match="got shape"):
        P.as_pose_array(np.zeros((2, 3, 3)))
    for call, name in ((lambda: kitti_odometry_errors(np.zeros((2, 5)), straight(2)), "gt_poses"),
                       (lambda: kitti_odometry_errors(straight(2), np.zeros((2, 5))), "pred_poses"),
                       (lambda: P.odometry_segment_errors(np.zeros((2, 5)), straight(2)), "gt_poses"),
                       (lambda: P.odometry_segment_errors(straight(2), np.zeros((2, 5))), "pred_poses"),
                       (lambda: chain_relative_poses(np.zeros((2, 5))), "relative poses"),
                       (lambda: five_frame_ate(np.zeros((2, 5)), straight(1)), "gt_poses"),
                       (lambda: five_frame_ate(straight(2), np.zeros((1, 5))), "pred_relative")):
        with pytest.raises(ValueError, match=f"^{name}: expected"):
            call()
    gt = torch.tensor([[100.0, 0, 50], [0, 80, 40], [0, 0, 1]], requires_grad=True)
    pred = torch.tensor([[[110.3, 0, 45.1], [0, 80.7, 44.9], [0, 0, 1]]], requires_grad=True)
    e = intrinsics_errors(gt, pred)
    g64, p64 = gt.detach().double().numpy(), pred.detach().double().numpy()[0]
    assert e["fx_err"] == float(100.0 * (p64[0, 0] - g64[0, 0]) / g64[0, 0])  # computed in float64
    assert e["cy_abs_err"] == float(abs(100.0 * (p64[1, 2] - g64[1, 2]) / g64[1, 2]))


def test_pooled_metrics_follow_the_same_arguments():
    gt = np.array([[[10.0, 10.0, 20.0, 90.0]], [[10.0, 1e-4, 40.0, 40.0]]])
    pred = np.array([[[12.0, 1e-4, 20.0, 5.0]], [[10.0, 3.0, 100.0, 20.0]]])
    kw = dict(crop=None, median_scaling=False)
    # valid GT (1e-3 < gt < 80): 10, 10, 20 | 10, 40, 40; predictions clamped to [1e-3, 80]
    g = np.array([10.0, 10, 20, 10, 40, 40])
    p = np.array([12.0, 1e-3, 20, 10, 80, 20])
    assert math.isclose(D.depth_errors(gt, pred, pooled=True, **kw)["abs_rel"], np.mean(np.abs(g - p) / g))
    p2 = np.clip(p, 5.0, 30.0)
    assert math.isclose(D.depth_errors(gt, pred, pooled=True, pred_min=5.0, pred_max=30.0, **kw)["abs_rel"],
                        np.mean(np.abs(g - p2) / g))
    g3 = np.array([10.0, 10, 20, 90, 10, 40, 40])  # gt_max 100 lets the 90 m pixel in
    p3 = np.array([12.0, 1e-3, 20, 5, 10, 80, 20])
    assert math.isclose(D.depth_errors(gt, pred, pooled=True, gt_max=100.0, **kw)["abs_rel"],
                        np.mean(np.abs(g3 - p3) / g3))
    med = D.depth_errors(gt, pred, pooled=True, crop=None)  # median scaling per image, then pooled
    assert med != D.depth_errors(gt, pred, pooled=True, **kw)
    big = np.full((1, 375, 1242), 10.0)
    big[0, :100] = 50.0  # outside the Garg crop
    assert D.depth_errors(big, np.full_like(big, 10.0), pooled=True, median_scaling=False)["abs_rel"] == 0.0
    one = np.zeros((1, 2, 2))
    one[0, 0, 0] = 5.0  # a single valid pixel in the whole set
    assert D.depth_errors(one, np.full((1, 2, 2), 2.5), pooled=True, crop=None)["abs_rel"] == 0.0
    with pytest.raises(ValueError, match="no image has a valid GT pixel"):
        D.depth_errors(np.zeros((1, 2, 2)), np.ones((1, 2, 2)), pooled=True, crop=None)
    with pytest.raises(ValueError, match="^gt: expected"):
        D.depth_errors(np.zeros((2, 2, 3, 3)), pred, pooled=True)
    with pytest.raises(ValueError, match="^pred: expected"):
        D.depth_errors(gt, np.zeros((2, 2, 3, 3)), pooled=True)
    with pytest.raises(ValueError, match=r"image 1: GT shape"):
        D.depth_errors([gt[0], gt[1]], [pred[0], pred[1][:, :-1]], pooled=True)
    nomed = D.get_protocol("kitti_eigen").with_(median_scaling=False, crop=None)
    assert nomed.evaluate(gt, pred) == nomed.evaluate(gt, pred, scale=1.0) != nomed.evaluate(gt, pred, scale=2.0)


def test_pose_arrays_are_float64_and_name_themselves():
    p = P.as_pose_array(straight(3).astype(np.float32))
    assert p.dtype == np.float64
    with pytest.raises(ValueError, match="^poses: expected"):
        P.as_pose_array(np.zeros((2, 5)))


def test_resize_takes_a_prediction_that_still_has_its_graph():
    d = torch.tensor([[1.0, 4.0]], requires_grad=True)
    out = resize_depth(d, (1, 4), "depth_bilinear_ac")
    assert torch.allclose(out.detach(), torch.tensor([[1.0, 2.0, 3.0, 4.0]]))
