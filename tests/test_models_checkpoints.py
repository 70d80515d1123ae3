"""Checkpoints: Monodepth2 release folders, MT-SfMLearner .ckpt files (built
here in their exact on-disk formats), the project's safetensors format,
ImageNet files, and clear errors for anything that does not fit."""
import os
import pickle
import sys
import types

import pytest
import torch

import robustbench_sfm as rb
from robustbench_sfm.models import checkpoints as ck
from robustbench_sfm.models.monodepth2 import Monodepth2DepthNet, Monodepth2PoseNet
from robustbench_sfm.models.resnet import ResNet
from robustbench_sfm.models.sfm import SfMModel
from robustbench_sfm.models.vit import VisionTransformer
from robustbench_sfm.models.zoo import zoo_config


def randomise(module, seed=0):
    """Non-default values everywhere (incl. BN statistics), so a load is visible."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in module.state_dict().items():
            if t.dtype.is_floating_point:
                t.copy_(torch.randn(t.shape, generator=g) * 0.05 + (1.0 if name.endswith("running_var") else 0.0))
                if name.endswith("running_var"):
                    t.abs_()
    return module


def images(h, w, n=2, seed=0):
    return torch.rand(n, 3, h, w, generator=torch.Generator().manual_seed(seed))


# ---------------------------------------------------------------- Monodepth2 folders
def write_monodepth2_release(folder, depth=18, drop_counters=False):
    d, p = randomise(Monodepth2DepthNet(depth), 1), randomise(Monodepth2PoseNet(depth), 2)
    ck.save_monodepth2_folder(folder, d, p, height=192, width=640)
    if drop_counters:  # released files may lack num_batches_tracked
        for name in ("encoder.pth", "pose_encoder.pth"):
            state = torch.load(folder / name, weights_only=True)
            torch.save({k: v for k, v in state.items() if not k.endswith("num_batches_tracked")}, folder / name)
    return d.eval(), p.eval()


@pytest.mark.parametrize("drop_counters", [False, True])
def test_monodepth2_folder_loads_strictly_and_reproduces_outputs(tmp_path, drop_counters):
    d, p = write_monodepth2_release(tmp_path / "mono_640x192", drop_counters=drop_counters)
    model = rb.create_model("monodepth2", checkpoint=str(tmp_path / "mono_640x192"))
    assert model.input_size == (192, 640)
    assert model.config()["depth"]["resnet_depth"] == 18
    x, y = images(192, 640, 1), images(192, 640, 1, seed=1)
    with torch.no_grad():
        assert torch.equal(model.disparities(x)[0], d(x)[0])
        assert torch.equal(model.pose(x, y, offset=1), p(x, y, 1)["T"])
    assert model.checkpoint_sha256 and len(model.checkpoint_sha256) == 64


def test_monodepth2_family_follows_a_resnet50_release(tmp_path):
    write_monodepth2_release(tmp_path / "r50", depth=50)
    model = rb.create_model("monodepth2", checkpoint=str(tmp_path / "r50"))
    assert model.config()["depth"]["resnet_depth"] == 50


def test_wrong_architecture_lists_the_mismatched_keys(tmp_path):
    write_monodepth2_release(tmp_path / "r18")
    with pytest.raises(ck.CheckpointError) as err:
        rb.create_model("cc", checkpoint=str(tmp_path / "r18"))  # C is ResNet-101
    msg = str(err.value)
    assert "r18/encoder.pth" in msg and "missing keys" in msg
    assert "encoder.layer3.6.conv1.weight" in msg or "mis-shaped" in msg
    assert msg.count(";") < 40  # the first few of each kind, not hundreds


def test_missing_release_files_are_named(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ck.CheckpointError, match="no encoder.pth"):
        rb.create_model("monodepth2", checkpoint=str(tmp_path / "empty"))
    write_monodepth2_release(tmp_path / "noheight")
    state = torch.load(tmp_path / "noheight" / "encoder.pth", weights_only=True)
    del state["height"]
    torch.save(state, tmp_path / "noheight" / "encoder.pth")
    with pytest.raises(ck.CheckpointError, match="missing the 'height' entry"):
        rb.create_model("monodepth2", checkpoint=str(tmp_path / "noheight"))


# ---------------------------------------------------------------- MT-SfMLearner .ckpt
def _fake_yacs():
    """A module named like yacs.config so the saved pickle references
    yacs.config.CfgNode, exactly as a real MT-SfMLearner .ckpt does."""
    yacs, config = types.ModuleType("yacs"), types.ModuleType("yacs.config")

    class CfgNode(dict):
        def __init__(self, **kw):  # the attributes a yacs CfgNode carries in its __dict__
            super().__init__(**kw)
            self.__dict__.update(__immutable__=False, __deprecated_keys__=set(), __renamed_keys__={},
                                 __new_allowed__=False)

    CfgNode.__module__, CfgNode.__qualname__ = "yacs.config", "CfgNode"
    config.CfgNode = CfgNode
    yacs.config = config
    return yacs, config, CfgNode


def write_mt_ckpt(path, name, size, *, mim=False, seed=3):
    model = SfMModel(zoo_config(name, size))
    randomise(model.depth_net, seed)
    randomise(model.pose_net, seed + 1)
    state = {**{f"model.depth_net.{k}": v for k, v in model.depth_net.state_dict().items()},
             **{f"model.pose_net.{k}": v for k, v in model.pose_net.state_dict().items()}}
    if mim:
        state["model.depth_net.encoder.encoder.mask_token"] = torch.zeros(1, 1, 96)
    yacs, config_mod, CfgNode = _fake_yacs()
    sys.modules["yacs"], sys.modules["yacs.config"] = yacs, config_mod
    try:
        cfg = CfgNode(model=CfgNode(name="SelfSupModel"),
                      datasets=CfgNode(augmentation=CfgNode(image_shape=(192, 640))))
        torch.save({"config": cfg, "epoch": 19, "state_dict": state,
                    "depth_optimizer": {"state": {}, "param_groups": [{"lr": 1e-5, "params": [0]}]},
                    "pose_optimizer": {"state": {}, "param_groups": [{"lr": 1e-5, "params": [0]}]},
                    "depth_scheduler": {"step_size": 15, "gamma": 0.1, "last_epoch": 19},
                    "pose_scheduler": {"step_size": 15, "gamma": 0.1, "last_epoch": 19}}, path)
    finally:
        del sys.modules["yacs"], sys.modules["yacs.config"]
    return model.eval()


@pytest.mark.parametrize("name", ["tt_deit", "tt_pvt_k"])
def test_mt_ckpt_loads_strictly_without_yacs(tmp_path, name):
    src = write_mt_ckpt(tmp_path / "19_0.120.ckpt", name, "demo")
    assert "yacs" not in sys.modules
    model = rb.create_model(name, checkpoint=str(tmp_path / "19_0.120.ckpt"), size="demo")
    x, y = images(96, 320, 1), images(96, 320, 1, seed=5)
    with torch.no_grad():
        assert torch.equal(model.depth(x), src.depth(x))
        assert torch.equal(model.pose(x, y), src.pose(x, y))
        if name.endswith("_k"):
            assert torch.equal(model.intrinsics(x, y), src.intrinsics(x, y))


def test_mt_ckpt_intrinsics_head_mismatch_points_to_the_right_model(tmp_path):
    write_mt_ckpt(tmp_path / "k.ckpt", "tt_deit_k", "demo")
    with pytest.raises(ck.CheckpointError, match="--model tt_deit_k"):
        rb.create_model("tt_deit", checkpoint=str(tmp_path / "k.ckpt"), size="demo")


def test_mimdepth_mask_token_is_tolerated(tmp_path):
    write_mt_ckpt(tmp_path / "mim.ckpt", "tt_deit", "demo", mim=True)
    rb.create_model("tt_deit", checkpoint=str(tmp_path / "mim.ckpt"), size="demo")


def test_old_packnet_key_names_are_renamed(tmp_path):
    src = write_mt_ckpt(tmp_path / "a.ckpt", "tt_deit", "demo")
    ckpt = dict(ck.safe_torch_load(tmp_path / "a.ckpt"))
    ckpt["state_dict"] = {k.replace("model.depth_net", "disp_network").replace("model.pose_net", "pose_network"): v
                          for k, v in ckpt["state_dict"].items()}
    ckpt.pop("config")
    torch.save(ckpt, tmp_path / "old.ckpt")
    model = rb.create_model("tt_deit", checkpoint=str(tmp_path / "old.ckpt"), size="demo")
    x = images(96, 320, 1)
    with torch.no_grad():
        assert torch.equal(model.depth(x), src.depth(x))


@pytest.mark.slow
def test_paper_size_deit_ckpt_roundtrip(tmp_path):
    src = write_mt_ckpt(tmp_path / "paper.ckpt", "tt_deit_k", "paper")
    model = rb.create_model("tt_deit_k", checkpoint=str(tmp_path / "paper.ckpt"))
    x = images(192, 640, 1)
    with torch.no_grad():
        assert torch.equal(model.depth(x), src.depth(x))


def test_pickle_code_is_never_executed(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with open(tmp_path / "evil.ckpt", "wb") as f:
        pickle.dump({"state_dict": {}, "x": Evil()}, f)
    with pytest.raises(ck.CheckpointError, match="evil.ckpt"):
        rb.create_model("tt_deit", checkpoint=str(tmp_path / "evil.ckpt"), size="demo")
    assert not marker.exists()


def test_html_download_is_recognised(tmp_path):
    (tmp_path / "weights.ckpt").write_text("<!DOCTYPE html><html>Google Drive</html>")
    with pytest.raises(ck.CheckpointError, match="HTML page"):
        rb.create_model("tt_deit", checkpoint=str(tmp_path / "weights.ckpt"))


# ---------------------------------------------------------------- project format
def test_project_checkpoint_roundtrip(tmp_path):
    src = rb.create_model("ct_k")
    randomise(src.depth_net, 7)
    path = src.save(tmp_path / "ct_k.safetensors")
    model = rb.create_model("ct_k", checkpoint=path)
    assert model.config()["size"] == "demo"
    x, y = images(96, 320, 2), images(96, 320, 2, seed=9)
    with torch.no_grad():
        assert torch.equal(model.depth(x), src.depth(x))
        assert torch.equal(model.intrinsics(x, y), src.intrinsics(x, y))
    with open(path, "rb") as f:  # safetensors: an 8-byte header length then JSON, no pickle
        assert f.read(9)[8:9] == b"{"


def test_project_checkpoint_of_another_architecture_fails_before_compute(tmp_path):
    path = rb.create_model("cc").save(tmp_path / "cc.safetensors")
    with pytest.raises(ck.CheckpointError, match="different architecture"):
        rb.create_model("tt_deit", checkpoint=path)


def test_tampered_project_checkpoint_lists_keys(tmp_path):
    from safetensors.torch import save_file

    model = rb.create_model("monodepth2")
    state = model.state_dict()
    state.pop("depth_net.decoder.decoder.13.conv.weight")
    state["depth_net.extra"] = torch.zeros(1)
    state["pose_net.decoder.net.3.bias"] = torch.zeros(7)
    import json

    save_file({k: v.contiguous() for k, v in state.items()}, str(tmp_path / "bad.safetensors"),
              metadata={"config": json.dumps(model.config())})
    with pytest.raises(ck.CheckpointError) as err:
        rb.create_model("monodepth2", checkpoint=str(tmp_path / "bad.safetensors"))
    msg = str(err.value)
    assert "missing keys (1): decoder.decoder.13.conv.weight" in msg
    assert "unexpected keys (1): extra" in msg


def test_unknown_checkpoint_format(tmp_path):
    (tmp_path / "w.bin").write_bytes(b"\0" * 10)
    with pytest.raises(ck.CheckpointError, match="unknown format"):
        rb.create_model("cc", checkpoint=str(tmp_path / "w.bin"))


# ---------------------------------------------------------------- ImageNet weights
def test_imagenet_resnet_for_pose_repeats_and_halves_conv1(tmp_path):
    src = randomise(ResNet(18, width=16), 11)
    torch.save(src.state_dict(), tmp_path / "resnet18.pth")  # torchvision layout
    model = rb.create_model("monodepth2", pretrained=[str(tmp_path / "resnet18.pth")])
    w = src.conv1.weight
    assert torch.equal(model.depth_net.encoder.encoder.conv1.weight, w)
    assert torch.allclose(model.pose_net.encoder.encoder.conv1.weight, torch.cat([w, w], 1) / 2)
    assert torch.equal(model.pose_net.encoder.encoder.layer4[1].conv2.weight, src.layer4[1].conv2.weight)


def test_imagenet_deit_resizes_position_grid_and_drops_head(tmp_path):
    src = VisionTransformer(img_size=(224, 224), embed_dim=96, depth=4, num_heads=2)
    randomise(src, 12)
    state = dict(src.state_dict())
    state["head.weight"], state["head.bias"] = torch.zeros(1000, 96), torch.zeros(1000)
    torch.save({"model": state}, tmp_path / "deit.pth")  # DeiT release layout
    model = rb.create_model("tt_deit", pretrained=str(tmp_path / "deit.pth"))
    vit = model.depth_net.encoder.encoder
    assert vit.pos_embed.shape == (1, 6 * 20 + 1, 96)
    assert torch.equal(vit.pos_embed[:, 0], src.pos_embed[:, 0])  # cls position kept
    grid = src.pos_embed[:, 1:].reshape(1, 14, 14, 96).permute(0, 3, 1, 2)
    expect = torch.nn.functional.interpolate(grid, size=(6, 20), mode="bicubic", align_corners=False)
    assert torch.allclose(vit.pos_embed[:, 1:], expect.permute(0, 2, 3, 1).reshape(1, 120, 96), atol=1e-6)
    pose_w = model.pose_net.encoder.encoder.patch_embed.proj.weight
    w = src.patch_embed.proj.weight
    assert torch.allclose(pose_w, torch.cat([w, w], 1) / 2)


def test_imagenet_file_of_the_wrong_backbone(tmp_path):
    torch.save(ResNet(18, width=16).state_dict(), tmp_path / "r.pth")
    with pytest.raises(ck.CheckpointError, match="no resnet encoder"):
        rb.create_model("tt_deit", pretrained=str(tmp_path / "r.pth"))


def test_checkpoints_without_their_suffix_are_told_by_content(tmp_path):
    """`rbsfm train --out runs/tt_deit` writes a file that `--checkpoint runs/tt_deit` loads."""
    torch.manual_seed(0)
    src = rb.create_model("tt_deit")
    src.save(tmp_path / "runs" / "tt_deit")
    model = rb.create_model("tt_deit", checkpoint=str(tmp_path / "runs" / "tt_deit"))
    x = images(96, 320, n=1)
    with torch.no_grad():
        assert torch.equal(model.depth(x), src.depth(x))
    write_mt_ckpt(tmp_path / "release_without_suffix", "tt_deit", "demo")
    assert ck.detect_format(tmp_path / "release_without_suffix") == "mt-ckpt"


def test_train_out_round_trips_through_the_cli(tmp_path):
    from robustbench_sfm.cli import main

    out = tmp_path / "runs" / "md2"
    assert main(["train", "--model", "monodepth2", "--steps", "1", "--batch-size", "1", "--out", str(out)]) == 0
    assert main(["run", "--model", "monodepth2", "--checkpoint", str(out), "--limit", "1", "--quiet",
                 "--results", str(tmp_path / "r")]) == 0
