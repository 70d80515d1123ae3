"""RoboDepth's three extra corruptions, KITTI-C's scores, and the depth-aware
corruptions, checked against their formulas; where their depth comes from;
KITTI-C trees written and read back."""
import numpy as np
import pytest
from PIL import Image, ImageOps

from corruptions import KITTI_C_NAMES, corrupt, corrupt_batch, corrupt_depth_aware
from corruptions import depth_aware as D
from corruptions import robodepth as RD
from robustbench_sfm import results as R
from robustbench_sfm.cards import job_key
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness.runner import benchmark
from robustbench_sfm.measure.scene_depth import SKY_METRES, nearest_fill, resolve_source
from robustbench_sfm.reporting.kitti_c_scores import BASELINE, scores
from robustbench_sfm.suites import CLEAN, Perturbation, Suite

RNG = np.random.default_rng(0)
IMAGE = RNG.integers(0, 256, (64, 96, 3), dtype=np.uint8)


# ----------------------------------------------------------------- RoboDepth's extras
@pytest.mark.parametrize("severity", [1, 2, 3, 4, 5])
def test_color_quant_keeps_exactly_the_top_bits(severity):
    out = corrupt(IMAGE, "color_quant", severity)
    bits = 6 - severity
    assert np.array_equal(out, IMAGE & ~np.uint8((1 << (8 - bits)) - 1))
    assert np.array_equal(out, np.asarray(ImageOps.posterize(Image.fromarray(IMAGE), bits)))


def test_dark_without_noise_is_the_gamma_map():
    x = IMAGE / 255.0
    for s, (c, _, _) in enumerate(RD.ROBODEPTH_PARAMS["dark"], 1):
        expect = ((x - x.min()) / (x.max() - x.min())) ** 2 * c
        assert np.array_equal(RD.dark_map(x, s), expect)


def flat(value=200, size=(200, 200)):
    img = np.zeros((*size, 3), np.uint8)
    img[: size[0] // 2] = value  # the other half is black, so imadjust maps `value` to its upper bound
    return img


@pytest.mark.parametrize("severity", [1, 3, 5])
def test_dark_noise_is_poisson_gaussian_with_the_tables_parameters(severity):
    c, photons, sigma = RD.ROBODEPTH_PARAMS["dark"][severity - 1]
    out = RD.dark(flat(), severity, np.random.default_rng(severity))[:100] / 255.0
    mean, var = c, c / photons + sigma**2
    n = out.size
    assert abs(out.mean() - mean) < 4 * np.sqrt(var / n)
    assert out.var() == pytest.approx(var, rel=0.05)


@pytest.mark.parametrize("severity", [1, 2])
def test_iso_noise_is_poisson_25_then_gaussian_0_7_sigma(severity):
    photons, sigma = RD.ROBODEPTH_PARAMS["iso_noise"][severity - 1]
    assert sigma == pytest.approx(0.7 * (0.08, 0.12)[severity - 1])
    x = 128 / 255.0
    out = RD.iso_noise(np.full((200, 200, 3), 128, np.uint8), severity, np.random.default_rng(7)) / 255.0
    var = x / photons + sigma**2
    assert abs(out.mean() - x) < 4 * np.sqrt(var / out.size)
    assert out.var() == pytest.approx(var, rel=0.05)


@pytest.mark.parametrize("name", ["dark", "iso_noise", "color_quant"])
def test_extras_same_seed_same_bytes_whatever_the_workers(name):
    imgs = [IMAGE, IMAGE[::-1].copy(), IMAGE[:, ::-1].copy()]
    a = corrupt_batch(imgs, name, 4, seed=3)
    b = corrupt_batch(imgs, name, 4, seed=3, processes=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert np.array_equal(corrupt(IMAGE, name, 4, 11), corrupt(IMAGE, name, 4, 11))


# ----------------------------------------------------------------- RoboDepth's scores
def test_robodepth_scores_reproduce_monodepth2s_published_mrr_and_mce():
    dee2 = {c: v[1] for c, v in BASELINE.items() if c != "clean"}
    s = scores(dee2, BASELINE["clean"][1])
    assert s["mrr"] == pytest.approx(84.456, abs=5e-4)  # listed 84.46
    assert s["mce"] == pytest.approx(100.0) and s["rmce"] == pytest.approx(100.0)
    assert sorted(dee2) == sorted(KITTI_C_NAMES)
    for d1, d2, _ in BASELINE.values():  # DEE2 = DEE1 / 2, to the three decimals RoboDepth prints
        assert abs(d1 / 2 - d2) <= 0.0005 + 1e-12
    # a model 10 % better everywhere: CE 90 %, its mRR from its own clean score
    s = scores({c: 0.9 * v for c, v in dee2.items()}, 0.9 * BASELINE["clean"][1])
    assert s["mce"] == pytest.approx(90.0)


# ----------------------------------------------------------------- depth-aware
def two_planes(near=5.0, far=20.0, size=(64, 96)):
    d = np.full(size, far)
    d[:, : size[1] // 2] = near
    return d


def test_fog_3d_follows_its_transmittance_nearer_is_clearer_and_severity_is_monotone():
    img = np.full((64, 96, 3), 40, np.uint8)
    img[::2] = 220
    depth = two_planes()
    a = img.mean() / 255.0
    last = None
    for s in range(1, 6):
        out = corrupt_depth_aware(img, depth, "fog_3d", s).astype(float) / 255.0
        for d, cols in ((5.0, slice(0, 48)), (20.0, slice(48, 96))):
            t = np.exp(-D.PARAMS_3D["fog_3d"][s - 1] * d / D.FOG_METRES_PER_UNIT)
            expect = t * img[:, cols] / 255.0 + a * (1 - t)
            assert np.abs(out[:, cols] - expect).max() <= 1.0 / 255 + 1e-9
        change = np.abs(out - img / 255.0)
        assert change[:, :48].mean() < change[:, 48:].mean()  # the near plane is clearer
        if last is not None:
            assert change.mean() > last
        last = change.mean()


def test_a_plane_at_the_focus_distance_is_unchanged_and_radii_follow_the_formula():
    plane = np.full((64, 96), 12.0)
    for which in ("near_focus", "far_focus"):
        assert np.array_equal(corrupt_depth_aware(IMAGE, plane, which, 5), IMAGE)
    depth = np.linspace(2.0, 60.0, 64 * 96).reshape(64, 96)
    q, f, r = D.focus_radii(depth, 3, "near_focus")
    assert f == q[0] and np.allclose(r, 5 * np.abs(q - q[0]) / q)
    q, f, r = D.focus_radii(depth, 3, "far_focus")
    assert f == q[7] and np.allclose(r, 3.5 * np.abs(q - q[7]) / q)
    out = corrupt_depth_aware(IMAGE, depth, "near_focus", 5).astype(float)
    err = np.abs(out - IMAGE)
    assert err[:8].mean() < err[-8:].mean()  # in focus near, blurred far


def test_large_blurs_on_a_downsampled_copy_differ_by_a_fraction_of_a_grey_level():
    smooth = np.asarray(Image.fromarray(IMAGE).resize((640, 192), Image.Resampling.BILINEAR)).astype(np.float32)
    full = D._gaussian(smooth / 255.0, 30.0)
    fast = D.gaussian_layer(smooth / 255.0, 30.0)
    assert np.abs(full - fast).mean() * 255 < 0.5


def test_motion_blur_length_scales_with_inverse_depth():
    depth = two_planes(5.0, 20.0)
    q = D.quantiles(depth)
    for which in ("xy_motion_blur_layered", "z_motion_blur_layered"):
        lengths = D.motion_lengths(depth, 5, which, 96, rng=1)
        k_near, _, _ = D.membership(np.array([5.0]), q)
        k_far, _, _ = D.membership(np.array([20.0]), q)
        assert lengths[k_near[0]] / lengths[k_far[0] + 1] == pytest.approx(4.0, rel=0.01)
        out = corrupt_depth_aware(IMAGE, depth, which, 5, rng=1).astype(float)
        err = np.abs(out - IMAGE)
        assert err[8:-8, 8:40].mean() > err[8:-8, 56:88].mean()  # the near plane is blurred more


def test_depth_aware_corruptions_need_dense_positive_depth():
    with pytest.raises(ValueError, match="dense, finite and > 0"):
        corrupt_depth_aware(IMAGE, np.zeros((64, 96)), "fog_3d", 1)
    with pytest.raises(ValueError, match="shape"):
        corrupt_depth_aware(IMAGE, np.ones((10, 10)), "fog_3d", 1)
    with pytest.raises(ValueError, match="needs the image's depth"):
        corrupt(IMAGE, "fog_3d", 1)


# ----------------------------------------------------------------- the depth source
def test_nearest_fill_is_deterministic_exact_at_gt_and_puts_the_sky_far():
    rng = np.random.default_rng(5)
    sparse = np.where(rng.random((40, 60)) < 0.05, rng.uniform(3, 70, (40, 60)), 0.0)
    sparse[:10] = 0.0  # no LiDAR above row 10
    a, b = nearest_fill(sparse), nearest_fill(sparse)
    assert a.tobytes() == b.tobytes()
    ok = sparse > 0
    assert np.array_equal(a[ok], sparse[ok]) and (a > 0).all()
    top = ok.argmax(axis=0)
    assert all((a[: top[c], c] == max(SKY_METRES, sparse.max())).all() for c in range(60) if ok[:, c].any())


def test_the_depth_source_is_part_of_the_card_identity():
    base = dict(model="m", weights_sha256="a", dataset="d", split="s", perturbation="fog_3d", level=5.0,
                protocol_version="1", seed=0)
    keys = {job_key(**base), job_key(**base, corruption_depth="gt/nearest-fill-v1"),
            job_key(**base, corruption_depth="model:tt_deit@0123456789ab/median-gt")}
    assert len(keys) == 3


class NoDepth:
    class S:
        id, depth_gt = "x/0", None

    def __getitem__(self, i):
        return self.S()


def test_the_model_under_test_is_refused_as_its_own_depth_source_and_no_depth_is_an_error(tmp_path):
    import robustbench_sfm as rb
    from robustbench_sfm.digests import weights_sha256
    from robustbench_sfm.training.demo_zoo import demo_checkpoint

    demo = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", progress=False)))
    sha = weights_sha256(demo.modules())[0]
    with pytest.raises(InputError, match="weights of the model under test"):
        resolve_source("monodepth2", {"name": "monodepth2", "weights_sha256": sha}, NoDepth())
    # the same weights under another name, in another file, are still the model under test
    copy = demo.save(tmp_path / "renamed.safetensors")
    with pytest.raises(InputError, match="weights of the model under test"):
        resolve_source(f"monodepth2:{copy}", {"name": "my_model", "weights_sha256": sha}, NoDepth())
    params, locators = resolve_source("monodepth2", {"name": "tt_deit", "weights_sha256": "x"}, NoDepth())
    assert params == {"depth": f"model:monodepth2@{sha[:12]}/median-gt"}  # named by its weights: what the card says
    # resolved at planning like the model under test: where a job opens it is a locator, never on a card
    assert locators["depth_model"]["origin"] == "demo"
    assert locators["depth_model"]["checkpoint"] == str(demo_checkpoint("monodepth2", progress=False))
    with pytest.raises(InputError, match="no GT depth"):
        resolve_source("gt", {"name": "tt_deit"}, NoDepth())


def test_corruptions_3d_cards_name_their_depth_and_a_model_source_changes_the_numbers(tmp_path):
    suite = Suite("mini-3d", "1", "test", (CLEAN, Perturbation("corruption", "fog_3d", 5.0)))
    benchmark("monodepth2", suite, limit=2, results=str(tmp_path / "gt"), progress=False, threads=1)
    benchmark("monodepth2", suite, limit=2, results=str(tmp_path / "ref"), progress=False, threads=1,
              corruption_depth="tt_deit")
    gt = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "gt")}
    ref = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "ref")}
    assert gt["fog_3d"]["perturbation"]["params"]["depth"] == "gt/nearest-fill-v1"
    assert ref["fog_3d"]["perturbation"]["params"]["depth"].startswith("model:tt_deit@")
    assert gt["fog_3d"]["key"] != ref["fog_3d"]["key"] and gt["clean"]["key"] == ref["clean"]["key"]
    assert gt["fog_3d"]["metrics"]["rmse"] != ref["fog_3d"]["metrics"]["rmse"]
    assert gt["fog_3d"]["metrics"]["rmse"] > gt["clean"]["metrics"]["rmse"]  # fog hurts


# ----------------------------------------------------------------- KITTI-C trees
def test_export_kitti_c_and_read_it_back_scores_what_on_the_fly_scores(tmp_path, rbsfm_env):
    from conftest import run_cli

    r = run_cli(["export-corrupted", "--suite", "kitti-c", "--corruptions", "dark,fog,iso_noise", "--severities",
                 "2", "--limit", "3", "--out", str(tmp_path / "kc"), "--quiet"], env=rbsfm_env)
    assert r.returncode == 0, r.stderr
    suite = Suite("mini-kc", "1", "test", tuple(Perturbation("corruption", n, 2.0)
                                                for n in ("dark", "fog", "iso_noise")))
    benchmark("monodepth2", suite, limit=3, results=str(tmp_path / "fly"), progress=False, threads=1)
    benchmark("monodepth2", suite, limit=3, results=str(tmp_path / "read"), progress=False, threads=1,
              corrupted_from=str(tmp_path / "kc"))
    fly = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "fly")}
    read = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "read")}
    for name in ("dark", "fog", "iso_noise"):
        assert read[name]["perturbation"]["params"]["stored"].startswith("tree:")
        assert read[name]["key"] != fly[name]["key"]
        assert read[name]["metrics"] == fly[name]["metrics"]
    with pytest.raises(InputError, match="no folder snow/2/"):
        benchmark("monodepth2", Suite("x", "1", "x", (Perturbation("corruption", "snow", 2.0),)), limit=3,
                  results=str(tmp_path / "bad"), progress=False, corrupted_from=str(tmp_path / "kc"))


def test_kitti_c_layout_paths():
    from robustbench_sfm.data.stored import sample_path

    assert sample_path("kitti/2011_09_26/2011_09_26_drive_0002_sync/0000000069", "kitti-c") == \
        "kitti_data/2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png"
    assert sample_path("kitti/2011_09_26/2011_09_26_drive_0002_sync/0000000069_r", "kitti-c").endswith(
        "image_03/data/0000000069.png")
    assert sample_path("synthetic/test-00/000001", "kitti-c") == "test-00/000001.png"


def test_a_partial_kitti_c_tree_scores_from_the_cli_and_the_summary_says_what_it_misses(tmp_path, capsys):
    from robustbench_sfm.cli import main

    assert main(["export-corrupted", "--suite", "kitti-c", "--corruptions", "dark,fog", "--severities", "2",
                 "--limit", "2", "--out", str(tmp_path / "kc"), "--quiet"]) == 0
    args = ["run", "--model", "monodepth2", "--suite", "kitti-c", "--corrupted-from", str(tmp_path / "kc"),
            "--limit", "2", "--results", str(tmp_path / "r"), "--quiet"]
    assert main(args) == 2  # the whole suite: the tree lacks brightness/1/
    assert "no folder brightness/1/" in capsys.readouterr().err
    assert main([*args, "--corruptions", "dark,fog", "--severities", "2"]) == 0
    out = capsys.readouterr().out
    names = {c["perturbation"]["name"] for c in R.load_cards_list(tmp_path / "r")}
    assert names == {"clean", "dark", "fog"}
    assert "mCE (RoboDepth): incomplete, missing" in out and "not comparable with RoboDepth's table" not in out


def test_corruptions_selects_within_a_suite_in_runs_and_sweeps(tmp_path):
    from robustbench_sfm.harness.plan import plan_run
    from robustbench_sfm.harness.sweep import read_sweep

    p = plan_run("monodepth2", "corruptions", corruptions="snow,fog", severities="1,5", limit=1,
                 results=str(tmp_path / "r"), progress=False)
    assert sorted(j.label for j in p.jobs) == ["clean", "fog@1", "fog@5", "snow@1", "snow@5"]
    with pytest.raises(InputError, match="unknown corruption 'fogg'. Did you mean 'fog'"):
        plan_run("monodepth2", "corruptions", corruptions="fogg", progress=False)
    with pytest.raises(InputError, match="suite 'pgd' has no corruptions"):
        plan_run("monodepth2", "pgd", corruptions="fog", progress=False)
    f = tmp_path / "s.toml"
    f.write_text('suites = ["clean", "corruptions"]\ncorruptions = ["fog"]\n[[models]]\nname = "monodepth2"\n'
                 '[[datasets]]\ndata = "synthetic"\n')
    runs = read_sweep(f).runs
    assert [r.corruptions for r in runs] == [None, "fog"]
