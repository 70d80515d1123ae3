"""measure/attack_losses.py against hand-computed values and the properties
the attacks rely on: the scale-invariant log error ignores a global scale,
the RMSE closure is the card's RMSE rule (resize, median scaling, clamp,
valid pixels), the paper's PGD compares *clean* frames (so a prediction that
ignores the input gives the attack nothing to climb), and each name gets its
closure."""
import math

import pytest
import torch

from robustbench_sfm.errors import InputError
from robustbench_sfm.losses import LossConfig
from robustbench_sfm.measure.attack_losses import (
    appearance_closure,
    attack_loss,
    call_pose,
    gt_error_closure,
    gt_rmse_closure,
    gt_targets,
    scale_invariant_log_error,
)
from robustbench_sfm.measure.inputs import Batch
from robustbench_sfm.metrics import get_protocol

DDAD = get_protocol("ddad")  # 0 < gt < 200, no crop, median scaling, clamp [0, 200]
NO_SCALING = DDAD.with_(median_scaling=False)
H, W = 8, 16


class Fixed:
    """A depth-only model whose depth is ``value`` (a tensor or number), whatever the input."""

    capabilities = frozenset({"depth"})

    def __init__(self, value, follows_input: bool = False):
        self.value, self.follows_input = value, follows_input

    def depth(self, x):
        base = torch.as_tensor(self.value, dtype=x.dtype).expand(x.shape[0], 1, *x.shape[2:]).clone()
        return base * (1 + x.mean(1, keepdim=True)) if self.follows_input else base + 0 * x.sum()


def batch(gts, with_context=False):
    samples = []
    eye = torch.eye(4, dtype=torch.float64)
    shifted = eye.clone()
    shifted[0, 3] = 0.1  # the neighbour 10 cm to the side
    for i, g in enumerate(gts):
        gt = None if g is None else torch.as_tensor(g, dtype=torch.float32).expand(1, H, W).clone()
        K = torch.tensor([[10.0, 0, W / 2], [0, 10.0, H / 2], [0, 0, 1]])
        ctx = {1: torch.rand(3, H, W)} if with_context else {}
        samples.append(type("S", (), {"id": f"s{i}", "depth_gt": gt, "K": K, "context": ctx, "pose_gt": eye,
                                      "context_pose_gt": {1: shifted} if with_context else {}})())
    images = torch.rand(len(gts), 3, H, W)
    return Batch(samples, images, (1,) if with_context else ())


def test_the_scale_invariant_log_error_is_blind_to_scale_and_is_the_variance_of_the_log_ratio():
    gt = torch.tensor([2.0, 4.0, 8.0, 16.0])
    mask = torch.tensor([True, True, True, False])
    assert float(scale_invariant_log_error(3.7 * gt, gt, mask)) == pytest.approx(0.0, abs=1e-12)
    pred = gt * torch.exp(torch.tensor([0.0, 1.0, 2.0, 50.0]))  # e = 0, 1, 2 on the masked pixels
    assert float(scale_invariant_log_error(pred, gt, mask)) == pytest.approx(2 / 3)  # var(0, 1, 2)
    p = pred.clone().requires_grad_(True)
    zero = scale_invariant_log_error(p, gt, torch.zeros(4, dtype=torch.bool))
    assert float(zero.detach()) == 0.0
    zero.backward()  # no valid pixel: zero, still part of the graph (a batch mixes such images)
    assert torch.equal(p.grad, torch.zeros(4))


def test_gt_targets_are_the_samples_gt_and_the_protocol_s_mask_or_an_error_naming_the_sample():
    b = batch([10.0, 0.0])
    gts, masks = gt_targets(b, "cpu", DDAD, "needs GT")
    assert torch.equal(gts[0], torch.full((H, W), 10.0)) and masks[0].all() and not masks[1].any()
    with pytest.raises(InputError, match=r"needs GT; sample s1 has none \(use a split with depth\)"):
        gt_targets(batch([10.0, None]), "cpu", DDAD, "needs GT", "(use a split with depth)")


def test_the_rmse_closure_is_the_card_s_rmse_per_image():
    b = batch([10.0, 10.0, 0.0])
    depth = torch.tensor([12.0, 300.0, 5.0]).view(3, 1, 1, 1)
    loss = gt_rmse_closure(Fixed(depth), b, "cpu", NO_SCALING)(b.images)
    # |12 - 10| = 2; 300 is clamped to the protocol's 200: 190; no valid GT: 0
    assert loss.shape == (3,) and loss.tolist() == pytest.approx([2.0, 190.0, 0.0])
    scaled = gt_rmse_closure(Fixed(depth), b, "cpu", DDAD)(b.images)
    assert scaled[:2].tolist() == pytest.approx([0.0, 0.0], abs=1e-5)  # median scaling removes a global scale
    # a half-resolution prediction is resized to GT size first (a constant stays constant)
    low = gt_rmse_closure(Fixed(12.0), batch([10.0]), "cpu", NO_SCALING)(torch.rand(1, 3, H // 2, W // 2))
    assert float(low[0]) == pytest.approx(2.0)
    first_empty = batch([0.0, 10.0])  # an image without valid GT does not end the batch
    assert gt_rmse_closure(Fixed(12.0), first_empty, "cpu", NO_SCALING)(first_empty.images).tolist() == \
        pytest.approx([0.0, 2.0])
    floor = NO_SCALING.with_(min_depth=5.0)  # predictions are clamped below too, at the protocol's min depth
    assert float(gt_rmse_closure(Fixed(1.0), b, "cpu", floor)(b.images)[0]) == pytest.approx(5.0)


def test_the_rmse_closure_scales_by_the_median_ratio_on_valid_pixels():
    gt = torch.cat([torch.full((1, H, W // 2), 10.0), torch.full((1, H, W // 2), 20.0)], dim=2)
    pred = torch.cat([torch.full((1, 1, H, W // 2), 1.0), torch.full((1, 1, H, W // 2), 4.0)], dim=3)
    b = batch([gt])
    loss = float(gt_rmse_closure(Fixed(pred), b, "cpu", DDAD)(b.images)[0])
    # torch's median of an even count is the lower middle: gt 10, pred 1 -> scale 10: 10 and 40 vs 10 and 20
    assert loss == pytest.approx(math.sqrt((0 + 20 ** 2) / 2))


def test_the_gt_error_closure_is_blind_to_scale_and_floors_the_prediction():
    b = batch([10.0, 10.0])
    grad_free = gt_error_closure(Fixed(torch.tensor([5.0, 7.0]).view(2, 1, 1, 1)), b, "cpu", DDAD)(b.images)
    assert grad_free.tolist() == pytest.approx([0.0, 0.0], abs=1e-10)  # constant predictions: no log variance
    half = torch.cat([torch.full((1, 1, H, W // 2), 10.0), torch.zeros(1, 1, H, W // 2)], dim=3)
    loss = float(gt_error_closure(Fixed(half), batch([10.0]), "cpu", DDAD)(b.images[:1])[0])
    e0, e1 = 0.0, math.log(1e-3 / 10.0)  # the zero half floored at max(min_depth, 1e-3) = 1e-3
    assert loss == pytest.approx(((e0 - e1) / 2) ** 2, rel=1e-5)  # the variance of two equal halves


def test_call_pose_passes_the_frame_offset_only_to_models_that_take_it():
    class Plain:
        def pose(self, t, s):
            return ("plain", t, s)

    class WithOffset(Plain):
        pose_uses_offset = True

        def pose(self, t, s, offset):
            return ("offset", t, s, offset)

    assert call_pose(Plain(), 1, 2, -1) == ("plain", 1, 2)
    assert call_pose(WithOffset(), 1, 2, -1) == ("offset", 1, 2, -1)


def test_the_paper_s_loss_compares_clean_frames_so_an_input_blind_model_gives_no_gradient():
    b = batch([10.0, 10.0], with_context=True)
    blind = Fixed(10.0)
    for images, expect_zero in (("clean", True), ("perturbed", False)):
        loss_fn = appearance_closure(blind, b, "cpu", LossConfig(), images)
        assert loss_fn.gt_poses  # a depth-only model: the dataset's GT poses
        x = b.images.clone().requires_grad_(True)
        loss_fn(x).sum().backward()
        zero = float(x.grad.abs().max()) == 0.0
        assert zero == expect_zero, images  # 'perturbed' climbs through the pixels, not the prediction
    follows = appearance_closure(Fixed(10.0, follows_input=True), b, "cpu", LossConfig(), "clean")
    x = b.images.clone().requires_grad_(True)
    follows(x).sum().backward()
    assert float(x.grad.abs().max()) > 0  # through the depth the networks predict from x


def test_the_paper_s_loss_refuses_what_it_cannot_compute():
    with pytest.raises(InputError, match="loss_images: expected one of"):
        appearance_closure(Fixed(1.0), batch([1.0], True), "cpu", LossConfig(), "both")
    with pytest.raises(InputError, match="pgd needs neighbouring frames; sample s0 has none"):
        appearance_closure(Fixed(1.0), batch([1.0]), "cpu", LossConfig())
    no_poses = batch([1.0], True)
    no_poses.samples[0].context_pose_gt = {}
    with pytest.raises(InputError, match="depth-only model needs GT poses"):
        appearance_closure(Fixed(1.0), no_poses, "cpu", LossConfig())


def test_each_attack_name_gets_its_closure():
    b = batch([10.0], with_context=True)
    model = Fixed(12.0)
    for name, params, targeted in (("pgd", {}, False), ("pgd_perturbed_target", {}, False),
                                   ("pgd_gt", {}, False), ("flip_h", {}, True), ("flip_v", {}, True)):
        fn, is_targeted = attack_loss(model, b, name, params, "cpu", LossConfig(), NO_SCALING)
        assert is_targeted is targeted and torch.isfinite(fn(b.images)).all(), name
    for name, params, moves in (("pgd", {"loss_images": "perturbed"}, True), ("pgd_perturbed_target", {}, True),
                                ("pgd", {}, False)):
        fn, _ = attack_loss(model, b, name, params, "cpu", LossConfig(), NO_SCALING)
        x = b.images.clone().requires_grad_(True)
        fn(x).sum().backward()
        # an input-blind model: only a perturbed photometric target gives the loss a gradient
        assert (float(x.grad.abs().max()) > 0) is moves, (name, params)
    with pytest.raises(InputError, match="unknown attack 'pgd_typo'"):
        attack_loss(model, b, "pgd_typo", {}, "cpu", LossConfig(), NO_SCALING)


def test_the_depth_directions_push_the_mean_log_depth_without_reading_gt():
    from robustbench_sfm.measure.attack_losses import depth_direction_closure

    model = Fixed(torch.tensor([1.0, math.e]).view(2, 1, 1, 1))
    x = torch.rand(2, 3, H, W)
    assert depth_direction_closure(model, "far")(x).tolist() == pytest.approx([0.0, 1.0])
    assert depth_direction_closure(model, "near")(x).tolist() == pytest.approx([0.0, -1.0])
    assert float(depth_direction_closure(Fixed(0.0), "far")(x)[0]) == pytest.approx(math.log(1e-3))  # floored
    follows = Fixed(10.0, follows_input=True)
    x.requires_grad_(True)
    depth_direction_closure(follows, "far")(x).sum().backward()
    assert float(x.grad.min()) > 0  # brighter pixels give larger depth here: 'far' climbs by brightening
    with pytest.raises(InputError, match="depth direction: expected one of far, near, got 'up'"):
        depth_direction_closure(model, "up")


class Full:
    """A model with pose, intrinsics and multi-scale disparities, each a function of its inputs."""

    capabilities = frozenset({"depth", "pose", "intrinsics"})

    def __init__(self):
        self.pose_calls, self.k_calls = [], []

    def disparities(self, x):
        d = 0.05 + 0.1 * x.mean(1, keepdim=True)
        return [d, torch.nn.functional.avg_pool2d(d, 2)]

    def depth(self, x):
        return 1 / self.disparities(x)[0]

    def pose(self, target, source):
        self.pose_calls.append((target, source))
        T = torch.eye(4).repeat(target.shape[0], 1, 1)
        T[:, 0, 3] = 0.05 + (target - source).mean(dim=(1, 2, 3))
        return T

    def intrinsics(self, target, source):
        self.k_calls.append((target, source))
        K = torch.tensor([[10.0, 0, W / 2], [0, 10.0, H / 2], [0, 0, 1]]).repeat(target.shape[0], 1, 1)
        return K * (1 + 0.1 * (target + source).mean(dim=(1, 2, 3))).view(-1, 1, 1)


def test_the_paper_s_loss_is_the_appearance_loss_of_the_model_s_own_pose_k_and_disparities():
    """Monodepth2's objective with everything predicted from x: the clean target, the clean neighbours,
    the pose net on (x, neighbour), K on (x, the last neighbour), every scale of the disparities."""
    from robustbench_sfm.losses import appearance_loss

    b = batch([10.0, 10.0], with_context=True)
    b.samples[0].context_pose_gt = {}  # a model with pose never needs the dataset's
    model, x, cfg = Full(), torch.rand(2, 3, H, W), LossConfig(smoothness_weight=0.01)
    sources = {1: torch.stack([s.context[1] for s in b.samples])}
    expected, _ = appearance_loss(b.images, sources, model.disparities(x), {1: model.pose(x, sources[1])},
                                  model.intrinsics(x, sources[1]), config=cfg)
    model.pose_calls.clear()
    model.k_calls.clear()
    loss_fn = appearance_closure(model, b, "cpu", cfg)
    got = loss_fn(x)
    assert not loss_fn.gt_poses and torch.allclose(got, expected)
    (pt, ps), (kt, ks) = model.pose_calls[0], model.k_calls[0]
    assert pt is x and torch.equal(ps, sources[1]) and kt is x and torch.equal(ks, sources[1])
    # each input matters: another K, pose or smoothness weight gives another loss
    assert not torch.allclose(appearance_closure(model, b, "cpu", LossConfig(smoothness_weight=0.5))(x), expected)
    model.capabilities = frozenset({"depth", "pose"})  # no K net: the dataset's K
    dataset_k, _ = appearance_loss(b.images, sources, model.disparities(x), {1: model.pose(x, sources[1])},
                                   torch.stack([s.K for s in b.samples]), config=cfg)
    assert torch.allclose(appearance_closure(model, b, "cpu", cfg)(x), dataset_k)
    assert not torch.allclose(dataset_k, expected)


def test_a_pose_net_that_takes_the_frame_offset_gets_it():
    class OffsetPose(Full):
        pose_uses_offset = True

        def pose(self, target, source, offset):
            self.offsets = [*getattr(self, "offsets", []), offset]
            return Full.pose(self, target, source)

    b = batch([10.0], with_context=True)
    model = OffsetPose()
    appearance_closure(model, b, "cpu", LossConfig())(b.images)
    assert model.offsets == [1]


def test_the_single_scale_path_uses_the_depth_and_the_loss_config():
    from robustbench_sfm.losses import appearance_loss

    b = batch([10.0], with_context=True)
    model, x = Fixed(10.0, follows_input=True), torch.rand(1, 3, H, W)
    sources = {1: b.samples[0].context[1][None]}
    from robustbench_sfm.data.sample import relative_pose

    poses = {1: relative_pose(b.samples[0].context_pose_gt[1], b.samples[0].pose_gt).float()[None]}
    for cfg in (LossConfig(), LossConfig(smoothness_weight=0.5, upsample="nearest")):
        expected, _ = appearance_loss(b.images, sources, None, poses, b.samples[0].K[None],
                                      depths=[model.depth(x)], config=cfg)
        assert torch.allclose(appearance_closure(model, b, "cpu", cfg)(x), expected)


def test_the_gt_closures_resize_by_the_protocol_s_rule():
    from robustbench_sfm.metrics import resize_depth

    ramp = torch.linspace(5.0, 40.0, (W // 2)).view(1, 1, 1, W // 2).expand(1, 1, H // 2, W // 2).clone()
    b = batch([10.0])
    for rule in ("disp_bilinear", "depth_bilinear_ac"):
        proto = NO_SCALING.with_(resize=rule)
        pred = resize_depth(ramp, (H, W), rule)[0, 0]
        rmse = float(gt_rmse_closure(Fixed(ramp), b, "cpu", proto)(torch.rand(1, 3, H // 2, W // 2))[0])
        assert rmse == pytest.approx(float(torch.sqrt(((pred.clamp(0, 200) - 10.0) ** 2).mean())), rel=1e-5), rule
        silog = float(gt_error_closure(Fixed(ramp), b, "cpu", proto)(torch.rand(1, 3, H // 2, W // 2))[0])
        e = torch.log(pred) - math.log(10.0)
        assert silog == pytest.approx(float(((e - e.mean()) ** 2).mean()), rel=1e-5), rule
