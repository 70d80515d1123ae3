"""The appearance loss on a constructed scene with exact GT (the synthetic world)."""
import pytest
import torch

from robustbench_sfm import geometry
from robustbench_sfm.data import relative_pose
from robustbench_sfm.data import synthetic as S
from robustbench_sfm.losses import LossConfig, appearance_loss, photometric_error, smoothness, ssim

CFG = S.SyntheticConfig(test_sequences=1, test_samples=3, test_stride=3)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    ds = S.SyntheticDataset("test", (96, 320), CFG, root=tmp_path_factory.mktemp("syn"), progress=False)
    s = ds[1]
    target = s.image[None]
    sources = {o: c[None] for o, c in s.context.items()}
    poses = {o: relative_pose(s.context_pose_gt[o], s.pose_gt).float()[None] for o in s.context}
    depth = s.depth_gt[None].clone()
    depth[depth == 0] = 100.0  # sky: as far as the depth range goes
    return target, sources, poses, s.K[None], depth


def disp_from_depth(depth):
    return ((1 / depth - 1 / 100.0) / (1 / 0.1 - 1 / 100.0)).clamp(0, 1)


def test_ssim_of_an_image_with_itself_is_one():
    x = torch.rand(2, 3, 20, 30)
    assert float(ssim(x, x).max()) == pytest.approx(0.0, abs=1e-6)  # loss = (1 - SSIM) / 2 = 0
    assert float(photometric_error(x, x).max()) == pytest.approx(0.0, abs=1e-6)
    assert float(ssim(x, 1 - x).mean()) > 0.3


def test_true_geometry_gives_a_much_lower_loss_than_wrong_depth(scene):
    target, sources, poses, K, depth = scene
    cfg = LossConfig(automask=False, smoothness_weight=0.0)
    true, _ = appearance_loss(target, sources, [disp_from_depth(depth)], poses, K, config=cfg)
    flat = torch.full_like(depth, float(depth[depth < 100].median()))
    wrong, _ = appearance_loss(target, sources, [disp_from_depth(flat)], poses, K, config=cfg)
    scaled, _ = appearance_loss(target, sources, [disp_from_depth(depth * 0.5)], poses, K, config=cfg)
    identity = torch.cat([photometric_error(sources[o], target) for o in sorted(sources)], 1).min(1)[0].mean()
    assert float(true) < 0.5 * float(wrong) and float(true) < 0.5 * float(scaled)
    assert float(true) < 0.5 * float(identity)
    assert float(true) < 0.05


def test_automask_prefers_identity_for_a_static_camera(scene):
    target, _, _, K, depth = scene
    same = {1: target.clone()}
    eye = {1: torch.eye(4)[None]}
    loss, info = appearance_loss(target, same, [disp_from_depth(depth)], eye, K)
    assert float(loss) < 1e-3  # nothing moved: the identity error (0) wins everywhere
    assert info["automasked_fraction"] > 0.99


def test_missing_neighbour_uses_the_feasible_pair(scene):
    target, sources, poses, K, depth = scene
    one = {1: sources[1]}
    loss, _ = appearance_loss(target, one, [disp_from_depth(depth)], {1: poses[1]}, K)
    assert loss.shape == (1,) and torch.isfinite(loss).all()
    with pytest.raises(ValueError, match="neighbouring"):
        appearance_loss(target, {}, [disp_from_depth(depth)], {}, K)


def test_gradients_reach_depth_pose_and_intrinsics(scene):
    target, sources, poses, K, depth = scene
    disp = disp_from_depth(depth * 1.1).requires_grad_(True)
    small = [torch.nn.functional.interpolate(disp, scale_factor=0.5, mode="bilinear")]
    pose = {o: p.clone().requires_grad_(True) for o, p in poses.items()}
    Kg = K.clone().requires_grad_(True)
    loss, _ = appearance_loss(target, sources, [disp] + small, pose, Kg)
    loss.sum().backward()
    for t in (disp, Kg, *pose.values()):
        assert t.grad is not None and float(t.grad.abs().sum()) > 0


def test_per_sample_losses_are_independent(scene):
    target, sources, poses, K, depth = scene
    disp = disp_from_depth(depth)
    b2 = lambda t: torch.cat([t, t.flip(-1)])  # noqa: E731
    loss2, _ = appearance_loss(b2(target), {o: b2(v) for o, v in sources.items()}, [b2(disp)],
                               {o: torch.cat([p, p]) for o, p in poses.items()}, torch.cat([K, K]))
    loss1, _ = appearance_loss(target, sources, [disp], poses, K)
    assert loss2.shape == (2,) and float(loss2[0]) == pytest.approx(float(loss1[0]), rel=1e-5)


def test_smoothness_is_edge_aware():
    disp = torch.zeros(1, 1, 8, 8)
    disp[..., 4:] = 1.0
    flat_img = torch.zeros(1, 3, 8, 8)
    edge_img = torch.zeros(1, 3, 8, 8)
    edge_img[..., 4:] = 1.0
    assert float(smoothness(disp + 0.5, edge_img)) < float(smoothness(disp + 0.5, flat_img))


def test_degenerate_projections_do_not_crash_the_warp():
    """Points at z ~ 0 and NaN depth give huge / NaN sampling coordinates, on
    which torch's CPU grid_sample reads out of bounds; the warp must survive
    them, keep finite output there and mark those pixels invalid."""

    src = torch.rand(1, 3, 8, 10)
    depth = torch.full((1, 1, 8, 10), 5.0)
    depth[0, 0, 2, 3] = float("nan")
    K = torch.tensor([[[10.0, 0, 5], [0, 10.0, 4], [0, 0, 1]]])
    T = torch.eye(4)[None].clone()
    T[0, 2, 3] = -5.0  # moves the plane z = 5 onto the source camera centre: z = 0 everywhere
    for padding in ("border", "zeros"):
        out, valid = geometry.warp(src, depth, T, K, padding=padding)
        assert out.shape == src.shape and torch.isfinite(out).all()
        assert not valid.any()
