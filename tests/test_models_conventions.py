"""Numerical behaviour and pose/intrinsics conventions of the bundled models,
checked with constructed weights and analytic inputs."""
import math

import numpy as np
import pytest
import torch
from conftest import run_cli
from scipy.spatial.transform import Rotation

import robustbench_sfm as rb
from robustbench_sfm import geometry
from robustbench_sfm.models.zoo import FAMILIES

DEMO_MODELS = sorted(FAMILIES) + ["tt_pvt_k", "cc_k"]


def imgs(n=2, seed=0, h=96, w=320):
    return torch.rand(n, 3, h, w, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("name", DEMO_MODELS)
def test_eval_outputs_are_deterministic_and_depth_in_range(name):
    m = rb.create_model(name)
    x, y = imgs(), imgs(seed=1)
    with torch.no_grad():
        d1, d2 = m.depth(x), m.depth(x)
        p1, p2 = m.pose(x, y), m.pose(x, y)
        extremes = m.depth(torch.cat([torch.zeros(1, 3, 96, 320), torch.ones(1, 3, 96, 320)]))
    assert torch.equal(d1, d2) and torch.equal(p1, p2)
    assert d1.shape == (2, 1, 96, 320) and p1.shape == (2, 4, 4)
    for d in (d1, extremes):
        assert float(d.min()) >= 0.1 - 1e-6 and float(d.max()) <= 100 + 1e-4
    assert torch.allclose(p1[:, 3], torch.tensor([0.0, 0, 0, 1]).expand(2, 4))
    assert m.capabilities == ({"depth", "pose", "intrinsics"} if name.endswith("_k") else {"depth", "pose"})


def test_depth_is_differentiable_wrt_the_input():
    m = rb.create_model("tt_deit")
    x = imgs(1).requires_grad_(True)
    m.depth(x).mean().backward()
    assert x.grad is not None and float(x.grad.abs().sum()) > 0


def test_disp_to_depth_range():
    _, d = geometry.disp_to_depth(torch.tensor([0.0, 1.0]))
    assert d.tolist() == pytest.approx([100.0, 0.1])


def set_pose_output(decoder, frame0, focal_bias=None, offset_bias=None):
    """Zero weights and chosen biases: the decoder then outputs exactly frame0
    (its 6 values are scaled by 0.01, hence the factor 100)."""
    with torch.no_grad():
        for conv in decoder.net:
            conv.weight.zero_()
            conv.bias.zero_()
        decoder.net[3].bias[:6] = 100 * torch.tensor(frame0, dtype=torch.float32)
        decoder.net[3].bias[6:] = 100 * torch.tensor([0.3, -0.2, 0.1, 5.0, 5.0, 5.0])  # frame 1: unused
        if focal_bias is not None:
            decoder.net[4].bias.copy_(torch.tensor(focal_bias))
            decoder.net[5].bias.copy_(torch.tensor(offset_bias))


def rz(t):
    c, s = math.cos(t), math.sin(t)
    return torch.tensor([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_monodepth2_axis_angle_and_inversion_for_previous_frames():
    m = rb.create_model("monodepth2")
    theta = 0.2
    set_pose_output(m.pose_net.decoder, [0, 0, theta, 1.0, 2.0, 3.0])  # axis-angle first, then translation
    seen = []
    m.pose_net.encoder.register_forward_pre_hook(lambda mod, args: seen.append(args[0]))
    x, y = imgs(1), imgs(1, seed=1)
    with torch.no_grad():
        nxt = m.pose(x, y, offset=1)[0]
        prev = m.pose(x, y, offset=-1)[0]
    assert torch.allclose(nxt[:3, :3], rz(theta), atol=1e-6)
    assert torch.allclose(nxt[:3, 3], torch.tensor([1.0, 2.0, 3.0]), atol=1e-6)  # M = T(t) R
    assert torch.allclose(prev, torch.inverse(nxt), atol=1e-5)  # a previous frame inverts
    assert torch.equal(seen[0], torch.cat([x, y], 1))  # [I_0, I_f] for f > 0
    assert torch.equal(seen[1], torch.cat([y, x], 1))  # temporal order [I_f, I_0] for f < 0


def mt_model(name, pose_order):
    from robustbench_sfm.models.sfm import SfMModel
    from robustbench_sfm.models.zoo import zoo_config

    cfg = zoo_config(name, "demo")
    cfg["pose"]["pose_order"] = pose_order
    return SfMModel(cfg).eval()


@pytest.mark.parametrize("name", ["tt_deit", "tt_pvt"])
def test_mtsfmlearner_decoder_rotation_then_translation_euler_no_inversion(name):
    m = mt_model(name, "target_first")  # the released checkpoints' convention
    a, b, c = 0.1, -0.2, 0.3
    # the decoder's raw channels: Euler angles first, then translation (docs/PROTOCOLS.md §2.7);
    # MT-SfMLearner reorders them to [t, r] before pose_vec2mat
    set_pose_output(m.pose_net.decoder, [a, b, c, 1.0, 2.0, 3.0])
    seen = []
    m.pose_net.encoder.register_forward_pre_hook(lambda mod, args: seen.append(args[0]))
    x, y = imgs(1), imgs(1, seed=1)
    with torch.no_grad():
        nxt, prev = m.pose(x, y, offset=1)[0], m.pose(x, y, offset=-1)[0]
    expect = torch.tensor(Rotation.from_euler("XYZ", [a, b, c]).as_matrix(), dtype=torch.float32)  # Rx Ry Rz
    assert torch.allclose(nxt[:3, :3], expect, atol=1e-6)
    assert not torch.allclose(nxt[:3, :3], torch.tensor(Rotation.from_euler("xyz", [a, b, c]).as_matrix(),
                                                         dtype=torch.float32), atol=1e-3)
    assert torch.allclose(nxt[:3, 3], torch.tensor([1.0, 2.0, 3.0]))
    assert torch.equal(nxt, prev)  # target first for both neighbours, no inversion
    assert torch.equal(seen[0], torch.cat([x, y], 1)) and torch.equal(seen[1], torch.cat([x, y], 1))


def test_mt_pose_in_temporal_order_inverts_for_previous_frames():
    m = mt_model("tt_deit", "temporal")  # the demo models' convention
    set_pose_output(m.pose_net.decoder, [0.0, 0.1, 0.0, 0.5, 0.0, -1.0])
    seen = []
    m.pose_net.encoder.register_forward_pre_hook(lambda mod, args: seen.append(args[0]))
    x, y = imgs(1), imgs(1, seed=1)
    with torch.no_grad():
        nxt, prev = m.pose(x, y, offset=1)[0], m.pose(x, y, offset=-1)[0]
    assert torch.allclose(prev, torch.inverse(nxt), atol=1e-5)
    assert torch.equal(seen[0], torch.cat([x, y], 1)) and torch.equal(seen[1], torch.cat([y, x], 1))
    assert rb.create_model("tt_deit").pose_net.pose_order == "temporal"
    from robustbench_sfm.models.zoo import zoo_config

    assert zoo_config("tt_deit", "paper")["pose"].get("pose_order", "target_first") == "target_first"


@pytest.mark.parametrize("name", ["tt_deit_k", "cc_k"])
def test_learned_intrinsics_follow_the_mtsfmlearner_rule(name):
    m = rb.create_model(name)
    set_pose_output(m.pose_net.decoder, [0.0] * 6, focal_bias=[0.5, 0.7], offset_bias=[0.2, -0.1])
    with torch.no_grad():
        K = m.intrinsics(imgs(1), imgs(1, seed=1))[0]
    sp = lambda v: math.log1p(math.exp(v))  # noqa: E731 softplus
    h, w = 96, 320
    expect = torch.tensor([[sp(0.5) * w, 0, (0.2 + 0.5) * h], [0, sp(0.7) * w, (-0.1 + 0.5) * h], [0, 0, 1]])
    assert torch.allclose(K, expect, atol=1e-4)  # both principal-point terms use the height


def test_model_without_head_has_no_intrinsics():
    with pytest.raises(NotImplementedError):
        rb.create_model("cc").intrinsics(imgs(1), imgs(1))


def test_rodrigues_and_inverse():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(5, 3)) * 0.5
    R = geometry.rot_from_axisangle(torch.tensor(v, dtype=torch.float64))[:, :3, :3].numpy()
    assert np.allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-7)
    t = torch.tensor(rng.normal(size=(5, 1, 3)))
    aa = torch.tensor(v).unsqueeze(1)
    fwd = geometry.transformation_from_parameters(aa, t)
    inv = geometry.transformation_from_parameters(aa, t, invert=True)
    # exact up to the 1e-7 that Monodepth2 adds to the angle when normalising the axis
    assert torch.allclose(fwd @ inv, torch.eye(4, dtype=torch.float64).expand(5, 4, 4), atol=1e-6)


def test_cli_lists_the_zoo(rbsfm_env):
    out = run_cli(["models"], env=rbsfm_env)
    assert out.returncode == 0, out.stderr
    import re

    for name in ("monodepth2", "cc", "ct", "tc", "tt_deit", "tt_pvt", "tt_deit_k", "tt_pvt_k", "cc_k",
                 "monodepth2_noise_aug", "monodepth2_blur_aug", "monodepth2_adv4", "monodepth2_prefilter"):
        assert f"\n{name} " in out.stdout
    assert "depth+pose+intrinsics" in out.stdout and "192x640" in out.stdout and "96x320" in out.stdout
    assert re.search(r"\ntt_deit +tt ", out.stdout)  # the alias, in its column
