"""The paper configurations' state dicts equal the reference key lists in
tests/data/checkpoints one for one (key, shape and order). Built on the
meta device: no memory, no initialisation cost."""
from pathlib import Path

import pytest
import torch

from robustbench_sfm.models.monodepth2 import Monodepth2DepthNet, Monodepth2PoseNet
from robustbench_sfm.models.sfm import SfMModel
from robustbench_sfm.models.zoo import zoo_config

REF = Path(__file__).resolve().parent / "data" / "checkpoints"


def reference(name):
    path = REF / name
    if not path.exists():
        pytest.fail(f"reference key list {path} is missing")
    sections, cur = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("## "):
            cur = line[3:].split(" ")[0]
            sections[cur] = []
        elif line and not line.startswith("#"):
            key, shape = line.rsplit(" (", 1)
            sections[cur].append((key, tuple(int(s) for s in shape.rstrip(")").split(",") if s.strip())))
    return sections


def keys(module, prefix=""):
    return [(prefix + k, tuple(v.shape)) for k, v in module.state_dict().items()]


@pytest.mark.parametrize("name, ref_file", [("tt_deit_k", "mtsfmlearner_deit_keys.txt"),
                                            ("tt_pvt_k", "mtsfmlearner_pvt_keys.txt")])
def test_mtsfmlearner_paper_models_match_reference_keys(name, ref_file):
    ref = reference(ref_file)
    with torch.device("meta"):
        model = SfMModel(zoo_config(name, "paper"))
    assert model.input_size == (192, 640)
    assert keys(model.depth_net, "model.depth_net.") == ref["depth_net"]
    assert keys(model.pose_net, "model.pose_net.") == ref["pose_net"]
    # the learned-intrinsics head is what the _k models add
    with torch.device("meta"):
        plain = SfMModel(zoo_config(name[:-2], "paper"))
    extra = {k for k, _ in ref["pose_net"]} - {k for k, _ in keys(plain.pose_net, "model.pose_net.")}
    assert extra == {f"model.pose_net.decoder.net.{i}.{p}" for i in (4, 5) for p in ("weight", "bias")}


def test_mtsfmlearner_parameter_counts():
    counts = {"mtsfmlearner_deit_keys.txt": ("tt_deit_k", 183876164, 94727312),
              "mtsfmlearner_pvt_keys.txt": ("tt_pvt_k", 64919084, 63881080)}
    for _, (name, depth, pose) in counts.items():
        with torch.device("meta"):
            m = SfMModel(zoo_config(name, "paper"))
        assert sum(p.numel() for p in m.depth_net.parameters()) == depth
        assert sum(p.numel() for p in m.pose_net.parameters()) == pose


@pytest.mark.parametrize("depth", [18, 50])
def test_monodepth2_release_files_match_reference_keys(depth):
    ref = reference(f"monodepth2_resnet{depth}_keys.txt")
    with torch.device("meta"):
        d, p = Monodepth2DepthNet(depth), Monodepth2PoseNet(depth)
    assert keys(d.encoder) == ref["encoder.pth"]
    assert keys(d.decoder) == ref["depth.pth"]
    assert keys(p.encoder) == ref["pose_encoder.pth"]
    assert keys(p.decoder) == ref["pose.pth"]


def test_feature_shapes_at_paper_size_follow_the_reference():
    """Forward shapes listed at the end of the reference files (DeiT)."""
    ref_depth = [(1, 96, 48, 160), (1, 768, 24, 80), (1, 1536, 12, 40), (1, 3072, 6, 20)]
    with torch.device("meta"):
        m = SfMModel(zoo_config("tt_deit_k", "paper"))
        x = torch.empty(1, 3, 192, 640)
        feats = m.depth_net.encoder(x)
        disps = m.depth_net(x)
        pose_feats = m.pose_net.encoder(torch.empty(1, 6, 192, 640))
    assert [tuple(f.shape) for f in feats] == ref_depth
    assert [tuple(d.shape) for d in disps] == [(1, 1, 192, 640), (1, 1, 96, 320), (1, 1, 48, 160), (1, 1, 24, 80)]
    assert tuple(pose_feats[-1].shape) == (1, 2048, 6, 20)
