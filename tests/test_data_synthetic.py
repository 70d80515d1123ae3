"""The embedded synthetic world: deterministic, cached, a valid SfM dataset."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from robustbench_sfm import geometry
from robustbench_sfm.data import make_loader, open_dataset, relative_pose
from robustbench_sfm.data import synthetic as S
from robustbench_sfm.data import world as W
from robustbench_sfm.data.sample import resize_sample

TINY = S.SyntheticConfig(train_sequences=2, train_frames=40, val_sequences=1, val_frames=6, test_sequences=2,
                         test_samples=5, test_stride=4, odom_sequences=1, odom_length=120.0)


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    return tmp_path_factory.mktemp("synthetic")


def dataset(split, root, size=(96, 320), config=TINY):
    return S.SyntheticDataset(split, size, config, root=root, progress=False)


def test_splits_shapes_and_ids(tiny_root):
    test = dataset("test", tiny_root)
    assert len(test) == 10
    s = test[0]
    assert s.id == "synthetic/test-00/000001" and s.image.shape == (3, 96, 320)
    assert s.depth_gt.shape == (1, 96, 320) and sorted(s.context) == [-1, 1]
    assert s.pose_gt.dtype == torch.float64 and s.K.shape == (3, 3)
    assert float(s.image.min()) >= 0 and float(s.image.max()) <= 1
    train = dataset("train", tiny_root)
    assert len(train) == 2 * 38 and train[0].depth_gt is None  # frames with both neighbours
    odom = dataset("odom", tiny_root)
    assert sorted(odom[0].context) == [1] and sorted(odom[len(odom) - 1].context) == [-1]


def test_depth_is_exact_on_the_ground_and_zero_in_the_sky(tiny_root):
    s = dataset("test", tiny_root)[0]
    d = s.depth_gt[0]
    sky_rows = torch.nonzero(d == 0)[:, 0]
    assert len(sky_rows) > 0 and float(sky_rows.max()) < float(s.K[1, 2])  # sky only above the horizon
    assert float(d[d > 0].min()) > 0.5  # every surface point has a real depth
    # bottom row centre is road at depth h * fy / (v - cy), unless a car is there
    fy, cy = float(s.K[1, 1]), float(s.K[1, 2])
    v = 95
    expected = W.CAMERA_HEIGHT * fy / (v - cy)
    assert float(d[v, 160]) == pytest.approx(expected, rel=1e-5)


def test_generation_is_deterministic_and_cached(tmp_path, capsys):
    cfg = S.SyntheticConfig(seed=3, test_sequences=1, test_samples=2, test_stride=2)
    a = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path / "a", progress=True)
    assert "rendering synthetic test split" in capsys.readouterr().err
    b = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path / "b", progress=False)
    for name in ("images", "depth", "poses"):
        assert np.array_equal(np.load(a.root / "00" / f"{name}.npy"), np.load(b.root / "00" / f"{name}.npy"))
    again = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path / "a", progress=True)
    assert capsys.readouterr().err == ""  # served from the cache
    assert again.root == a.root
    other_cfg = S.SyntheticConfig(seed=4, test_sequences=1, test_samples=2, test_stride=2)
    other = S.SyntheticDataset("test", (96, 320), other_cfg, root=tmp_path / "a", progress=False)
    assert not np.array_equal(other[0].image, a[0].image)


def test_generator_version_change_regenerates(tmp_path, monkeypatch):
    cfg = S.SyntheticConfig(test_sequences=1, test_samples=1, test_stride=2)
    a = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path, progress=False)
    monkeypatch.setattr(W, "GENERATOR_VERSION", "999")
    b = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path, progress=False)
    assert a.root != b.root and "v999" in str(b.root)


def test_reprojection_with_gt_reproduces_the_image(tiny_root):
    """Warping frame t+1 (and t-1) into frame t with GT depth, pose and K
    reproduces frame t on non-occluded pixels: what makes it a valid SfM set."""
    ds = dataset("test", tiny_root)
    ratios, errors = [], []
    for i in range(len(ds)):
        s = ds[i]
        seq, p = ds.index[i]
        depth_all = ds._array(seq, "depth")
        d = s.depth_gt[None]
        for off in (-1, 1):
            T = relative_pose(s.context_pose_gt[off], s.pose_gt).float()[None]
            K = s.K[None]
            points = geometry.backproject(d.clamp(min=1e-3), torch.inverse(geometry._as4(K)))
            grid, z = geometry.project(points, K, T, 96, 320)
            warped = F.grid_sample(s.context[off][None], grid, align_corners=True, padding_mode="border")
            src_depth = torch.from_numpy(np.array(depth_all[p + off]))[None, None]
            seen = F.grid_sample(src_depth, grid, mode="nearest", align_corners=True)[0, 0]
            visible = (grid.abs() <= 1).all(-1)[0] & (d[0, 0] > 0) & ((seen - z[0, 0]).abs() < 0.02 * z[0, 0])
            assert float(visible.float().mean()) > 0.5
            e_warp = (warped[0] - s.image).abs().mean(0)[visible].mean()
            e_id = (s.context[off] - s.image).abs().mean(0)[visible].mean()
            errors.append(float(e_warp))
            ratios.append(float(e_warp / e_id))
    assert max(errors) < 0.02 and np.mean(ratios) < 0.3, (max(errors), np.mean(ratios))


def test_sequences_have_different_intrinsics(tiny_root):
    ds = dataset("train", tiny_root)
    k0, k1 = ds.sequence(0)["K"], ds.sequence(1)["K"]
    assert not np.allclose(k0, k1)
    fxn = k0[0, 0] / 320
    assert 0.5 <= fxn <= 0.66 and k0[0, 0] == pytest.approx(k0[1, 1])  # square pixels


def test_train_has_stationary_stretches():
    cfg = S.SyntheticConfig()
    found = 0
    for i in range(cfg.train_sequences):
        rng = np.random.default_rng([cfg.seed, S.SPLIT_CODE["train"], i])
        steps = np.diff(S._drive(cfg, "train", rng))
        found += int((steps == 0).sum())
    assert found >= 10


def test_default_odometry_sequences_are_longer_than_a_kilometre():
    cfg = S.SyntheticConfig()
    for i in range(cfg.odom_sequences):
        rng = np.random.default_rng([cfg.seed, S.SPLIT_CODE["odom"], i])
        dist = S._drive(cfg, "odom", rng)
        assert dist[-1] - dist[0] >= 1000.0
    assert cfg.odom_sequences >= 2


def test_paper_resolution_scales_k(tmp_path):
    cfg = S.SyntheticConfig(test_sequences=1, test_samples=1, test_stride=2)
    small = S.SyntheticDataset("test", (96, 320), cfg, root=tmp_path, progress=False)[0]
    big = S.SyntheticDataset("test", (192, 640), cfg, root=tmp_path, progress=False)[0]
    assert big.image.shape == (3, 192, 640)
    assert torch.allclose(big.K[:2], small.K[:2] * 2, rtol=1e-5)
    assert torch.equal(big.pose_gt, small.pose_gt)


def test_loader_batches_and_resize(tiny_root):
    ds = dataset("test", tiny_root)
    batch = next(iter(make_loader(ds, batch_size=3)))
    assert batch["image"].shape == (3, 3, 96, 320) and sorted(batch["context"]) == [-1, 1]
    assert batch["depth_gt"].shape == (3, 1, 96, 320) and len(batch["id"]) == 3
    r = resize_sample(ds[0], (48, 160))
    assert r.image.shape == (3, 48, 160) and r.context[1].shape == (3, 48, 160)
    assert torch.allclose(r.K[:2], ds[0].K[:2] / 2)
    assert r.depth_gt.shape == (1, 96, 320)


def test_open_dataset_spec_size(tmp_path, monkeypatch):
    monkeypatch.setenv("RBSFM_CACHE", str(tmp_path))
    with pytest.raises(Exception, match="multiples of 32"):
        open_dataset("synthetic:100x300", config=TINY)
