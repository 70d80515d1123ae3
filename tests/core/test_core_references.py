"""Geometry and the appearance loss against independent references: scipy's
rotations, closed forms (a plane seen after a sideways step), and a loss
written again here, loop by loop, from the formulas in docs/PROTOCOLS.md."""
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.spatial.transform import Rotation

from robustbench_sfm import geometry as G
from robustbench_sfm import losses as L

torch.set_default_dtype(torch.float32)


# ----------------------------------------------------------------- depth and rotations
def test_disp_to_depth_maps_the_sigmoid_onto_min_max_depth():
    d = torch.tensor([0.0, 0.5, 1.0])
    scaled, depth = G.disp_to_depth(d, 0.1, 100.0)
    expected = torch.tensor([0.01, 0.01 + 0.5 * 9.99, 10.0])
    assert torch.allclose(scaled, expected) and torch.allclose(depth, 1 / expected)
    _, depth = G.disp_to_depth(d, 0.5, 20.0)
    assert torch.allclose(depth[[0, 2]], torch.tensor([20.0, 0.5]))


@pytest.mark.parametrize("seed", range(3))
def test_axis_angle_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    vecs = np.concatenate([rng.normal(size=(5, 3)), 1e-4 * rng.normal(size=(2, 3))])
    R = G.rot_from_axisangle(torch.tensor(vecs, dtype=torch.float64).unsqueeze(1))
    assert R.shape == (7, 4, 4)
    np.testing.assert_allclose(R[:, :3, :3].numpy(), Rotation.from_rotvec(vecs).as_matrix(), atol=1e-6)
    np.testing.assert_array_equal(R[:, 3].numpy(), np.tile([0, 0, 0, 1.0], (7, 1)))
    np.testing.assert_array_equal(R[:, :3, 3].numpy(), 0)


def test_transformation_from_parameters_and_its_inverse():
    rng = np.random.default_rng(1)
    aa, t = rng.normal(size=(4, 1, 3)), rng.normal(size=(4, 1, 3))
    M = G.transformation_from_parameters(torch.tensor(aa), torch.tensor(t)).numpy()
    ref = np.tile(np.eye(4), (4, 1, 1))
    ref[:, :3, :3] = Rotation.from_rotvec(aa[:, 0]).as_matrix()
    ref[:, :3, 3] = t[:, 0]
    np.testing.assert_allclose(M, ref, atol=1e-6)
    Minv = G.transformation_from_parameters(torch.tensor(aa), torch.tensor(t), invert=True).numpy()
    np.testing.assert_allclose(Minv, np.linalg.inv(ref), atol=1e-6)
    np.testing.assert_array_equal(G.translation_matrix(torch.tensor([[1.0, 2, 3]]))[0].numpy(),
                                  [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])


def test_euler_and_pose_vector_match_scipy():
    rng = np.random.default_rng(2)
    vec = rng.normal(size=(5, 6))
    R = G.euler2mat(torch.tensor(vec[:, 3:])).numpy()
    # R = Rx Ry Rz: intrinsic rotations about x, then y, then z
    np.testing.assert_allclose(R, Rotation.from_euler("XYZ", vec[:, 3:]).as_matrix(), atol=1e-6)
    T = G.pose_vec2mat(torch.tensor(vec)).numpy()
    np.testing.assert_allclose(T[:, :3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T[:, :3, 3], vec[:, :3])
    np.testing.assert_array_equal(T[:, 3], np.tile([0, 0, 0, 1.0], (5, 1)))


# ----------------------------------------------------------------- intrinsics
def test_intrinsics_from_predictions_by_hand():
    K = G.intrinsics_from_predictions(torch.tensor([[0.5, 0.25]]), torch.tensor([[0.1, -0.2]]), height=100, width=200)
    np.testing.assert_allclose(K[0].numpy(), [[100, 0, 60], [0, 50, 30], [0, 0, 1]], atol=1e-5)


def test_scale_intrinsics_by_hand():
    K = torch.tensor([[[100.0, 0, 50], [0, 80, 40], [0, 0, 1]]])
    out = G.scale_intrinsics(K, 0.5, 0.25)
    np.testing.assert_allclose(out[0].numpy(), [[50, 0, 25], [0, 20, 10], [0, 0, 1]])
    assert K[0, 0, 0] == 100  # the input is left alone


# ----------------------------------------------------------------- warping
def test_pixel_grid_and_backprojection_by_hand():
    g = G.pixel_grid(2, 3)
    np.testing.assert_array_equal(g.numpy(), [[0, 1, 2, 0, 1, 2], [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1]])
    K = torch.tensor([[[2.0, 0, 1, 0], [0, 4.0, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
    depth = torch.full((1, 1, 2, 3), 3.0)
    X = G.backproject(depth, torch.inverse(K))[0].numpy()
    # pixel (x=2, y=1): ray ((2-1)/2, (1-0.5)/4, 1), times depth 3
    np.testing.assert_allclose(X[:, 5], [1.5, 0.375, 3.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(X[3], 1.0)


def test_projection_normalises_to_align_corners_coordinates():
    h, w = 4, 6
    K = torch.tensor([[[5.0, 0, 2.5], [0, 5.0, 1.5], [0, 0, 1]]])
    depth = torch.full((1, 1, h, w), 2.0)
    points = G.backproject(depth, torch.inverse(G._as4(K)))
    grid, z = G.project(points, K, torch.eye(4).unsqueeze(0), h, w)
    assert torch.allclose(z, depth)
    assert torch.allclose(grid[0, 0, 0], torch.tensor([-1.0, -1.0]), atol=1e-5)  # pixel (0, 0)
    assert torch.allclose(grid[0, h - 1, w - 1], torch.tensor([1.0, 1.0]), atol=1e-5)  # the last pixel
    assert torch.allclose(grid[0, 1, 3], torch.tensor([2 * 3 / 5 - 1, 2 * 1 / 3 - 1]), atol=1e-5)


def ramp(h, w, slope=0.01, offset=0.2, dtype=torch.float32):
    x = torch.arange(w, dtype=dtype)
    return (offset + slope * x).expand(1, 3, h, w).clone()


def test_warp_of_a_plane_after_a_sideways_step_shifts_by_f_t_over_d():
    h, w, f, d, tx = 8, 40, 20.0, 4.0, 0.6
    K = torch.tensor([[[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]]])
    T = torch.eye(4).unsqueeze(0)
    T[0, 0, 3] = tx  # a source camera at -tx: a target point at x appears at x + f tx / d in the source
    src = ramp(h, w)
    out, valid = G.warp(src, torch.full((1, 1, h, w), d), T, K)
    shift = f * tx / d  # 3 pixels
    expected = 0.2 + 0.01 * (torch.arange(w) + shift)
    inside = torch.arange(w) + shift <= w - 1
    assert torch.allclose(out[0, 0, 0, inside], expected[inside], atol=1e-5)
    assert valid[0, 0, 0, inside].all() and not valid[0, 0, 0, ~inside].any()
    assert torch.allclose(out[0, 0, 0, ~inside], src[0, 0, 0, -1].expand(int((~inside).sum())))  # border
    zeros, _ = G.warp(src, torch.full((1, 1, h, w), d), T, K, padding="zeros")
    assert (zeros[0, 0, 0, ~inside] < src[0, 0, 0, -1]).all()


def test_warp_with_the_identity_reproduces_the_source_and_uses_the_source_K():
    h, w = 6, 10
    src = torch.rand(2, 3, h, w, generator=torch.Generator().manual_seed(0))
    K = torch.tensor([[8.0, 0, 5], [0, 8.0, 3], [0, 0, 1]]).expand(2, 3, 3)
    depth = 1 + torch.rand(2, 1, h, w, generator=torch.Generator().manual_seed(1))
    out, valid = G.warp(src, depth, torch.eye(4).expand(2, 4, 4), K)
    assert torch.allclose(out, src, atol=1e-5) and valid[..., 1:-1, 1:-1].all()  # edges: float round-off
    K2 = K.clone()
    K2[:, 0, 2] += 1.0  # the source's principal point one pixel right: everything samples one pixel right
    out2, _ = G.warp(src, depth, torch.eye(4).expand(2, 4, 4), K, K_source=K2)
    assert torch.allclose(out2[..., :-1], src[..., 1:], atol=1e-5)


def test_points_behind_the_source_camera_are_invalid():
    h, w = 4, 4
    K = torch.tensor([[[4.0, 0, 2], [0, 4.0, 2], [0, 0, 1]]])
    T = torch.eye(4).unsqueeze(0)
    T[0, 2, 3] = -5.0  # the source camera 5 m ahead of points at 2 m
    _, valid = G.warp(torch.rand(1, 3, h, w), torch.full((1, 1, h, w), 2.0), T, K)
    assert not valid.any()


# ----------------------------------------------------------------- the loss, written again
def ref_ssim_loss(x, y):
    """Monodepth2's SSIM loss with avg_pool2d (an independent path from losses._box3)."""
    pad = lambda t: F.pad(t, (1, 1, 1, 1), mode="reflect")  # noqa: E731
    mu_x, mu_y = F.avg_pool2d(pad(x), 3, 1), F.avg_pool2d(pad(y), 3, 1)
    sx = F.avg_pool2d(pad(x * x), 3, 1) - mu_x**2
    sy = F.avg_pool2d(pad(y * y), 3, 1) - mu_y**2
    sxy = F.avg_pool2d(pad(x * y), 3, 1) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sx + sy + c2))
    return ((1 - s) / 2).clamp(0, 1)


def ref_photometric(a, b, alpha=0.85):
    return alpha * ref_ssim_loss(a, b).mean(1, keepdim=True) + (1 - alpha) * (a - b).abs().mean(1, keepdim=True)


def ref_warp(src, depth, T, K, padding="border"):
    """Per-pixel projection written out: X = D K^-1 p, p' = K (R X + t), normalised for align_corners."""
    b, _, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=src.dtype), torch.arange(w, dtype=src.dtype), indexing="ij")
    out = []
    for i in range(b):
        fx, fy, cx, cy = K[i, 0, 0], K[i, 1, 1], K[i, 0, 2], K[i, 1, 2]
        X = (xs - cx) / fx * depth[i, 0]
        Y = (ys - cy) / fy * depth[i, 0]
        Z = depth[i, 0]
        P = torch.stack([X, Y, Z], 0).reshape(3, -1)
        Q = T[i, :3, :3] @ P + T[i, :3, 3:]
        u = (fx * Q[0] + cx * Q[2]) / (Q[2] + 1e-7)  # the homogeneous K Q, divided by z + eps
        v = (fy * Q[1] + cy * Q[2]) / (Q[2] + 1e-7)
        grid = torch.stack([u / (w - 1) * 2 - 1, v / (h - 1) * 2 - 1], -1).reshape(1, h, w, 2)
        out.append(F.grid_sample(src[i : i + 1], grid.clamp(-2, 2), padding_mode=padding, align_corners=True))
    return torch.cat(out)


def ref_smoothness(disp, img):
    """Edge-aware smoothness by explicit differences of the mean-normalised disparity."""
    out = []
    for i in range(disp.shape[0]):
        d = disp[i, 0] / (disp[i, 0].mean() + 1e-7)
        dx = (d[:, :-1] - d[:, 1:]).abs() * torch.exp(-(img[i][:, :, :-1] - img[i][:, :, 1:]).abs().mean(0))
        dy = (d[:-1] - d[1:]).abs() * torch.exp(-(img[i][:, :-1] - img[i][:, 1:]).abs().mean(0))
        out.append(dx.mean() + dy.mean())
    return torch.stack(out)


def ref_appearance_loss(target, sources, disps, poses, K, automask=True, smooth=1e-3, upsample="bilinear",
                        alpha=0.85, padding="border", noise=None):
    """The loss and the share of scale-0 pixels won by an unwarped neighbour.
    noise: a generator for the 1e-5 identity noise (drawn as the loss draws it)."""
    h, w = target.shape[-2:]
    offsets = sorted(sources)
    total, share = 0, None
    ident = [ref_photometric(sources[o], target, alpha) for o in offsets] if automask else []
    if ident and noise is not None:
        n = torch.randn((target.shape[0], len(offsets), h, w), generator=noise, dtype=target.dtype) * 1e-5
        ident = [e + n[:, i : i + 1] for i, e in enumerate(ident)]
    for s, disp in enumerate(disps):
        up = F.interpolate(disp, size=(h, w), mode=upsample,
                           **({} if upsample == "nearest" else {"align_corners": False}))
        depth = 1 / (0.01 + (10 - 0.01) * up)
        errs = [ref_photometric(ref_warp(sources[o], depth, poses[o], K, padding), target, alpha) for o in offsets]
        stacked = torch.cat(errs + ident, 1)
        best, idx = stacked.min(1)
        if s == 0 and ident:
            share = (idx >= len(errs)).float().mean().item()
        small = target if disp.shape[-2:] == (h, w) else F.interpolate(
            target, size=disp.shape[-2:], mode="bilinear", align_corners=False, antialias=True)
        total = total + best.mean(dim=(1, 2)) + smooth / 2**s * ref_smoothness(disp, small)
    return total / len(disps), share


def loss_inputs(seed=0, b=2, h=12, w=20):
    g = torch.Generator().manual_seed(seed)
    target = torch.rand(b, 3, h, w, generator=g)
    sources = {-1: torch.rand(b, 3, h, w, generator=g), 1: torch.rand(b, 3, h, w, generator=g)}
    disps = [torch.rand(b, 1, h // 2**s, w // 2**s, generator=g) * 0.3 for s in range(3)]
    poses = {}
    for o in sources:
        T = torch.eye(4).repeat(b, 1, 1)
        T[:, :3, 3] = 0.2 * (torch.rand(b, 3, generator=g) - 0.5)
        T[:, :3, :3] = torch.tensor(Rotation.from_rotvec(0.05 * (torch.rand(b, 3, generator=g).numpy() - 0.5))
                                    .as_matrix(), dtype=torch.float32)
        poses[o] = T
    K = torch.tensor([[w * 0.6, 0, w / 2], [0, w * 0.6, h / 2], [0, 0, 1]]).expand(b, 3, 3).clone()
    K[1, 0, 0] *= 1.1
    return target, sources, disps, poses, K


@pytest.mark.parametrize("automask, smooth, upsample, alpha, padding", [
    (True, 1e-3, "bilinear", 0.85, "border"), (False, 1e-3, "bilinear", 0.85, "border"),
    (True, 0.0, "nearest", 0.85, "border"), (False, 0.5, "nearest", 0.85, "border"),
    (True, 1e-3, "bilinear", 0.5, "zeros")])
def test_appearance_loss_equals_the_formula_written_again(automask, smooth, upsample, alpha, padding):
    target, sources, disps, poses, K = loss_inputs()
    cfg = L.LossConfig(automask=automask, smoothness_weight=smooth, upsample=upsample, ssim_alpha=alpha,
                       padding=padding)
    got, info = L.appearance_loss(target, sources, disps, poses, K, config=cfg)
    want, share = ref_appearance_loss(target, sources, disps, poses, K, automask, smooth, upsample, alpha, padding)
    assert got.shape == (2,)
    assert torch.allclose(got, want, rtol=1e-5, atol=1e-6), (got, want)
    assert info["automasked_fraction"] == share and (share is None or 0.0 < share < 1.0)


def test_the_identity_noise_is_the_generators_draw_in_the_inputs_precision():
    target, sources, disps, poses, K = (x.double() if torch.is_tensor(x) else
                                        ({k: v.double() for k, v in x.items()} if isinstance(x, dict) else
                                         [d.double() for d in x]) for x in loss_inputs(seed=6))
    # neighbours close to the target: the unwarped (noised) errors win most pixels
    g = torch.Generator().manual_seed(8)
    sources = {o: (target + 0.01 * torch.rand(target.shape, generator=g, dtype=torch.float64)) for o in sources}
    got, info = L.appearance_loss(target, sources, disps, poses, K, identity_noise=torch.Generator().manual_seed(7))
    want, share = ref_appearance_loss(target, sources, disps, poses, K, noise=torch.Generator().manual_seed(7))
    plain, _ = ref_appearance_loss(target, sources, disps, poses, K)
    assert got.dtype == torch.float64 and share > 0.5
    assert (got - want).abs().max() < 1e-12 < (got - plain).abs().max() / 1e4  # the noise is there, and is that draw
    assert info["automasked_fraction"] == share


def test_automasked_fraction_counts_pixels_where_a_neighbour_unwarped_wins():
    target, sources, disps, poses, K = loss_inputs(seed=3)
    same = {o: target.clone() for o in sources}  # every unwarped neighbour equals the target: all masked
    _, info = L.appearance_loss(target, same, disps, poses, K)
    assert info["automasked_fraction"] == 1.0


def test_appearance_loss_from_metric_depths_uses_their_inverse():
    target, sources, disps, poses, K = loss_inputs(seed=1)
    depths = [1 / (0.01 + 9.99 * d) for d in disps]
    a, _ = L.appearance_loss(target, sources, None, poses, K, depths=depths,
                             config=L.LossConfig(smoothness_weight=0.0))
    b, _ = L.appearance_loss(target, sources, disps, poses, K, config=L.LossConfig(smoothness_weight=0.0))
    assert torch.allclose(a, b, rtol=1e-4)  # the same geometry (depths resized as inverse depth)


@pytest.mark.parametrize("automask, alpha", [(True, 0.85), (False, 0.85), (True, 0.4)])
def test_native_scales_score_each_scale_at_its_own_size(automask, alpha):
    target, sources, disps, poses, K = loss_inputs(seed=2)
    cfg = L.LossConfig(scales_at="native", smoothness_weight=0.0, automask=automask, ssim_alpha=alpha)
    got, _ = L.appearance_loss(target, sources, disps[:2], poses, K, config=cfg)
    down = lambda x, size: F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)  # noqa
    parts = []
    for disp in disps[:2]:
        size = disp.shape[-2:]
        t = down(target, size) if size != target.shape[-2:] else target
        srcs = {o: down(v, size) if size != target.shape[-2:] else v for o, v in sources.items()}
        Ks = G.scale_intrinsics(K, size[1] / target.shape[-1], size[0] / target.shape[-2])
        depth = 1 / (0.01 + 9.99 * disp)
        errs = [ref_photometric(ref_warp(srcs[o], depth, poses[o], Ks), t, alpha) for o in sorted(srcs)]
        if automask:
            errs += [ref_photometric(srcs[o], t, alpha) for o in sorted(srcs)]
        parts.append(torch.cat(errs, 1).min(1).values.mean(dim=(1, 2)))
    assert torch.allclose(got, sum(parts) / 2, rtol=1e-5, atol=1e-6)


def test_identity_noise_only_breaks_ties():
    target, sources, disps, poses, K = loss_inputs(seed=4)
    a, _ = L.appearance_loss(target, sources, disps, poses, K)
    b, _ = L.appearance_loss(target, sources, disps, poses, K, identity_noise=torch.Generator().manual_seed(0))
    assert not torch.equal(a, b) and torch.allclose(a, b, atol=1e-4)


def test_photometric_error_and_smoothness_equal_their_formulas():
    g = torch.Generator().manual_seed(5)
    a, b = torch.rand(2, 3, 7, 9, generator=g), torch.rand(2, 3, 7, 9, generator=g)
    assert torch.allclose(L.photometric_error(a, b), ref_photometric(a, b), atol=1e-6)
    assert torch.allclose(L.photometric_error(a, b, alpha=0.3), ref_photometric(a, b, 0.3), atol=1e-6)
    disp = torch.rand(2, 1, 7, 9, generator=g)
    assert torch.allclose(L.smoothness(disp, a), ref_smoothness(disp, a), atol=1e-6)
    d64, a64 = disp.double(), a.double()
    assert (L.smoothness(d64, a64) - ref_smoothness(d64, a64)).abs().max() < 1e-14  # the 1e-7 of the normalisation
    # by hand: a disparity step between the last two columns under a flat image (two equal rows)
    d = torch.tensor([[[[1.0, 1.0, 3.0], [1.0, 1.0, 3.0]]]])
    # normalised d = (0.6, 0.6, 1.8) per row: |dx| = (0, 1.2) -> mean 0.6; |dy| = 0
    assert math.isclose(L.smoothness(d, torch.zeros(1, 3, 2, 3)).item(), 0.6, rel_tol=1e-5)
    # an image edge at the same place damps it by e^-|dI|
    img = torch.zeros(1, 3, 2, 3)
    img[..., 2] = 0.5
    assert math.isclose(L.smoothness(d, img).item(), 0.6 * math.exp(-0.5), rel_tol=1e-5)


def test_loss_inputs_are_checked():
    target, sources, disps, poses, K = loss_inputs()
    with pytest.raises(ValueError, match="neighbouring"):
        L.appearance_loss(target, {}, disps, poses, K)
    with pytest.raises(ValueError, match="exactly one"):
        L.appearance_loss(target, sources, disps, poses, K, depths=disps)


# ----------------------------------------------------------------- float64, batches, 4x4 K, edge pixels
def test_geometry_keeps_float64_and_any_batch_size():
    rng = np.random.default_rng(7)
    aa, t = rng.normal(size=(3, 1, 3)), rng.normal(size=(3, 1, 3))
    M = G.transformation_from_parameters(torch.tensor(aa), torch.tensor(t))
    assert M.dtype == torch.float64 and M.shape == (3, 4, 4)
    ref = np.tile(np.eye(4), (3, 1, 1))
    ref[:, :3, :3] = Rotation.from_rotvec(aa[:, 0]).as_matrix()
    ref[:, :3, 3] = t[:, 0]
    np.testing.assert_allclose(M.numpy(), ref, atol=1e-6)  # the 1e-7 of the axis normalisation
    vec = torch.tensor(rng.normal(size=(3, 6)))
    T = G.pose_vec2mat(vec)
    assert T.dtype == torch.float64 and T.shape == (3, 4, 4)
    np.testing.assert_allclose(T[:, :3, :3].numpy(), Rotation.from_euler("XYZ", vec[:, 3:].numpy()).as_matrix(),
                               atol=1e-12)
    K = G.intrinsics_from_predictions(torch.tensor(rng.uniform(0.5, 1, (3, 2))),
                                      torch.tensor(rng.uniform(-0.1, 0.1, (3, 2))),
                                      height=10, width=30)
    assert K.dtype == torch.float64 and K.shape == (3, 3, 3)
    assert G.translation_matrix(torch.tensor([[1.0, 2, 3]], dtype=torch.float64)).dtype == torch.float64


def test_warp_in_float64_is_exact_and_takes_a_4x4_K():
    h, w, f, d, tx = 8, 40, 20.0, 4.0, 0.6
    K = torch.tensor([[[f, 0, w / 2], [0, f, h / 2], [0, 0, 1]]], dtype=torch.float64).repeat(3, 1, 1)
    T = torch.eye(4, dtype=torch.float64).repeat(3, 1, 1)
    T[:, 0, 3] = tx
    src = ramp(h, w, dtype=torch.float64).repeat(3, 1, 1, 1)
    depth = torch.full((3, 1, h, w), d, dtype=torch.float64)
    out, valid = G.warp(src, depth, T, K)
    assert out.dtype == torch.float64 and valid.shape == (3, 1, h, w)
    x = torch.arange(w, dtype=torch.float64)
    u = (x * d + f * tx) / (d + 1e-7)  # the projection divides K (X + t) by z + 1e-7
    inside = u <= w - 1
    expected = 0.2 + 0.01 * u
    assert (out[:, 0, 0, inside] - expected[inside]).abs().max() < 1e-12
    K4 = G._as4(K)
    assert K4.shape == (3, 4, 4) and K4.dtype == torch.float64 and torch.equal(G._as4(K4), K4)
    out4, valid4 = G.warp(src, depth, T, K4)
    assert torch.allclose(out4, out, atol=1e-12) and torch.equal(valid4, valid)


def test_near_points_are_valid_and_undefined_ones_sample_the_border():
    h, w = 4, 6
    K = torch.tensor([[[4.0, 0, 2.5], [0, 4.0, 1.5], [0, 0, 1]]])
    src = ramp(h, w)
    depth = torch.full((1, 1, h, w), 0.5)  # half a metre: in front of the camera
    _, valid = G.warp(src, depth, torch.eye(4).unsqueeze(0), K)
    assert valid[..., 1:-1, 1:-1].all()
    depth[0, 0, 2, 3] = float("nan")  # an undefined depth samples the border at +2 (bottom right), not the centre
    out, valid = G.warp(src, depth, torch.eye(4).unsqueeze(0), K)
    assert torch.allclose(out[0, :, 2, 3], src[0, :, -1, -1]) and not valid[0, 0, 2, 3]
    T = torch.eye(4).unsqueeze(0)
    T[0, 0, 3] = -1e20  # everything projects far to the left: the left border
    out, valid = G.warp(src, torch.ones(1, 1, h, w), T, K)
    assert torch.allclose(out, src[..., :1].expand_as(out)) and not valid.any()


def test_axis_angle_to_the_last_digit():
    vecs = np.array([[0.3, -0.2, 0.9], [1e-3, 2e-3, -1e-3]])
    R = G.rot_from_axisangle(torch.tensor(vecs).unsqueeze(1))[:, :3, :3].numpy()
    # Monodepth2 divides by |v| + 1e-7: written here with that epsilon, to 1e-12
    ref = []
    for v in vecs:
        angle = np.linalg.norm(v)
        k = v / (angle + 1e-7)
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        ref.append(np.cos(angle) * np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * np.outer(k, k))
    np.testing.assert_allclose(R, np.array(ref), atol=1e-12)
