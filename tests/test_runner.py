"""The benchmark runner: cards per perturbation, resumable, reproducible, and
every suite runs end to end (few samples keep it fast)."""

import pytest
import torch
from conftest import run_cli

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.errors import InputError
from robustbench_sfm.files import file_sha256
from robustbench_sfm.harness.runner import benchmark


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    torch.manual_seed(0)
    return rb.create_model("monodepth2").save(tmp_path_factory.mktemp("ck") / "md2.safetensors")


class DepthOnly(rb.ModelAdapter):
    """A tiny third-party model: depth only, so attacks must use GT poses and K."""

    name = "plugin_depth"
    input_size = (96, 320)

    def __init__(self):
        torch.manual_seed(1)
        self.net = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(),
                                       torch.nn.Conv2d(8, 1, 3, padding=1))

    def depth(self, images):
        return 1.0 + 30.0 * torch.sigmoid(self.net(images))

    def modules(self):
        return [self.net]


def test_clean_card_then_skip_on_rerun(ckpt, tmp_path, capsys):
    df = benchmark("monodepth2", "clean", checkpoint=ckpt, limit=3, results=str(tmp_path), progress=True)
    assert len(df) == 1 and df.loc[0, "n_images"] == 3 and df.loc[0, "perturbation"] == "clean"
    assert 0 < df.loc[0, "abs_rel"] < 10 and df.loc[0, "rmse"] > 0
    card = R.read_card(R.iter_card_files(tmp_path)[0])
    assert card["model"]["checkpoint_sha256"] == file_sha256(ckpt)
    assert card["dataset"]["kind"] == "synthetic" and card["dataset"]["split"] == "test"
    assert card["energy"]["joules"] is None and card["energy"]["reason"]
    assert isinstance(card["metrics"]["rmse"], float) and card["timings"]["seconds"] > 0
    capsys.readouterr()
    again = benchmark("monodepth2", "clean", checkpoint=ckpt, limit=3, results=str(tmp_path), progress=True)
    assert "card exists, skipped" in capsys.readouterr().err
    assert again.loc[0, "abs_rel"] == df.loc[0, "abs_rel"]


def test_corruption_suite_is_reproducible(ckpt, tmp_path):
    a = benchmark("monodepth2", "corruptions", checkpoint=ckpt, limit=2, results=str(tmp_path / "a"), progress=False)
    b = benchmark("monodepth2", "corruptions", checkpoint=ckpt, limit=2, results=str(tmp_path / "b"), progress=False,
                  workers=2)
    assert len(a) == 16 and set(a["perturbation"]) >= {"clean", "fog", "glass_blur", "jpeg_compression"}
    cols = ["perturbation", "abs_rel", "rmse"]
    pd_a = a[cols].sort_values("perturbation").reset_index(drop=True)
    pd_b = b[cols].sort_values("perturbation").reset_index(drop=True)
    assert pd_a.equals(pd_b)
    noise = a[a.perturbation == "gaussian_noise"].iloc[0]
    clean = a[a.perturbation == "clean"].iloc[0]
    assert noise["abs_rel"] != clean["abs_rel"]
    assert (a[a.perturbation != "clean"]["level"] == 5).all()


def test_pgd_on_a_depth_only_model_uses_gt_poses(tmp_path):
    from robustbench_sfm.suites import CLEAN, Suite, get_suite

    suite = Suite("pgd_small", "1", "test", (CLEAN,) + tuple(
        p for p in get_suite("pgd").perturbations if p.level in (1.0, 4.0)))
    df = benchmark(DepthOnly(), suite, limit=2, results=str(tmp_path), progress=False)
    assert len(df) == 3
    cards = {c["perturbation"]["level"]: c for c in R.load_cards_list(tmp_path)}
    assert cards[4.0]["perturbation"]["params"]["iterations"] == 5
    checks = cards[4.0]["checks"]
    assert checks["nonzero_gradients"]["ok"] is True and checks["deterministic"]["ok"] is True
    assert {"nonzero_gradients", "deterministic", "beats_random_noise", "attack_effect", "beats_uniform_noise",
            "loss_rose"} <= set(checks)
    assert "monotone_in_eps" not in checks  # judged where it is shown, from the cards of every eps (not stored)
    # judged by the prediction: errors against GT under attack and clean on the same images
    effect = checks["attack_effect"]
    assert effect["rmse_clean"] == pytest.approx(cards[None]["metrics"]["rmse"], rel=1e-6)
    assert effect["rmse_attacked"] == pytest.approx(cards[4.0]["metrics"]["rmse"], rel=1e-6)
    assert effect["prediction_change_rmse"] > 0
    assert cards[4.0]["flags"] == sorted(k for k, c in checks.items() if c.get("ok") is False)


def test_flip_suite_on_a_bundled_model(ckpt, tmp_path):
    df = benchmark("monodepth2", "flip", checkpoint=ckpt, limit=1, results=str(tmp_path), progress=False)
    assert len(df) == 7 and set(df["perturbation"]) == {"clean", "flip_h", "flip_v"}
    for card in (c for c in R.load_cards_list(tmp_path) if c["perturbation"]["kind"] == "attack"):
        checks = card["checks"]
        assert checks["beats_random_noise"]["ok"] is True, card["perturbation"]  # the loss beat uniform noise
        reach = checks["reaches_target"]  # and the prediction moved towards the mirrored clean depth
        assert reach["ok"] is True and reach["target_rmse_after"] < reach["target_rmse_before"]


def test_learned_intrinsics_errors_on_the_clean_card(tmp_path):
    path = rb.create_model("cc_k").save(tmp_path / "cck.safetensors")
    df = benchmark("cc_k", "clean", checkpoint=str(path), limit=2, results=str(tmp_path / "r"), progress=False)
    assert {"fx_err", "cx_err", "fy_err", "cy_err"} <= set(df.columns)


def test_unknown_and_impossible_requests(ckpt, tmp_path):
    with pytest.raises(InputError, match="Did you mean 'clean'"):
        benchmark("monodepth2", "claen", checkpoint=ckpt, results=str(tmp_path))
    with pytest.raises(InputError, match="CUDA"):
        if torch.cuda.is_available():
            pytest.skip("a GPU is present")
        benchmark("monodepth2", "clean", checkpoint=ckpt, results=str(tmp_path), device="cuda")


def test_run_uses_the_cached_demo_checkpoint(tmp_path, rbsfm_env):
    """A bundled model without shipped weights (tt_deit_k, alias tt_k) uses the one the cache holds."""
    import os

    from robustbench_sfm.training.demo_zoo import demo_path

    os.environ["RBSFM_CACHE"] = rbsfm_env["RBSFM_CACHE"]
    path = rb.create_model("tt_deit_k").save(demo_path("tt_deit_k"))
    out = run_cli(["run", "--model", "tt_k", "--suite", "clean", "--limit", "2", "--results", str(tmp_path / "r")],
                  env=rbsfm_env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "training it" not in out.stderr
    card = R.read_card(R.iter_card_files(tmp_path / "r")[0])
    assert card["model"]["checkpoint_sha256"] == file_sha256(path)
    assert "abs_rel" in out.stdout and "1 cards" in out.stdout


def test_missing_demo_checkpoint_is_trained_first(tmp_path, monkeypatch):
    from robustbench_sfm.training import demo_zoo, recipes

    monkeypatch.setattr(recipes, "DEMO_STEPS", 2)
    monkeypatch.setenv("RBSFM_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(recipes.Recipe, "val_limit", 2)
    df = benchmark("cc", "clean", limit=1, results=str(tmp_path / "r"), progress=False)  # cc: not shipped
    assert demo_zoo.demo_path("cc").exists()
    card = R.read_card(R.iter_card_files(tmp_path / "r")[0])
    assert card["model"]["checkpoint_sha256"] == file_sha256(demo_zoo.demo_path("cc"))
    assert len(df) == 1


def test_the_card_bars_eta_leaves_out_the_first_cards_set_up():
    import io

    from robustbench_sfm.harness.runner import CardBar

    clock = [0.0]
    bar = CardBar(total=10, file=io.StringIO(), mininterval=0, miniters=1)
    bar._time = lambda: clock[0]
    bar.start_t = bar.last_print_t = 0.0
    clock[0] = 100.0  # the first card: 99 s of rendering the split, 1 s of measuring
    bar.update(1)
    assert "<?" in bar.__str__(), "one card says nothing about the rate yet"
    clock[0] = 101.0
    bar.update(1)
    assert bar.format_dict["rate"] == 1.0
    assert "<00:08" in str(bar), str(bar)  # 8 cards left at 1 card/s, not 8 x 101 / 2 s
    bar.close()


def test_a_worker_opens_what_the_plan_resolved_and_never_trains(tmp_path, monkeypatch):
    """Only planning may train a missing demo checkpoint; a worker (open_context as job.py calls it, and the
    depth-aware corruptions' reference model) is refused, naming what to do, and the trainer never runs."""
    from robustbench_sfm.errors import InputError
    from robustbench_sfm.harness.context import RunSetup, open_context
    from robustbench_sfm.loader import Resolved
    from robustbench_sfm.measure import scene_depth
    from robustbench_sfm.options import ExecutionOptions, RunOptions
    from robustbench_sfm.training import trainer
    from robustbench_sfm.vocabulary import Origin

    monkeypatch.setenv("RBSFM_CACHE", str(tmp_path / "empty-cache"))
    monkeypatch.setattr(trainer, "train", lambda *a, **k: pytest.fail("a worker started training"))
    setup = RunSetup.of(RunOptions(model="cc", data="synthetic", results=str(tmp_path / "r")), ExecutionOptions())
    with pytest.raises(InputError, match="was not planned .* a worker opens what plan\\(\\) resolved and never trains"):
        open_context(setup)  # a setup no plan resolved
    elsewhere = Resolved(Origin.DEMO, str(tmp_path / "empty-cache" / "demo" / "cc.pt"))  # resolved elsewhere
    with pytest.raises(InputError, match="is not on this machine, and a worker never trains"):
        open_context(setup.resolved(elsewhere))
    with pytest.raises(InputError, match="a worker never trains"):  # the reference model as planning located it
        scene_depth.reference_model({"model": "cc", "origin": elsewhere.origin, "checkpoint": elsewhere.checkpoint})
    with pytest.raises(InputError, match="'demo' is a name, not a file"):
        scene_depth.reference_model({"model": "cc", "origin": Origin.DEMO, "checkpoint": "demo"})


def test_benchmarks_signature_is_the_option_classes():
    """benchmark() shows every option it takes (help(), IDEs), generated from RunOptions / ExecutionOptions."""
    import inspect
    from dataclasses import fields

    import robustbench_sfm as rb
    from robustbench_sfm.harness.runner import benchmark
    from robustbench_sfm.options import ExecutionOptions, RunOptions

    assert inspect.signature(rb.benchmark).parameters.keys() == inspect.signature(benchmark).parameters.keys()
    params = inspect.signature(benchmark).parameters
    expected = {f.name: f.default for cls in (RunOptions, ExecutionOptions) for f in fields(cls)}
    assert set(params) == {"model", "suite", "data", "progress"} | set(expected)
    assert all(params[n].default == d for n, d in expected.items() if n not in ("model", "suite", "data"))
    assert params["suite"].default == "clean" and params["weights"].kind is inspect.Parameter.KEYWORD_ONLY


def test_every_input_is_checked_once_where_its_options_are_made():
    """The data spec, the suite with its levels and corruption selection, and the executor are refused as the
    option objects are made (so the CLI, sweep files and benchmark() refuse alike, before anything loads);
    the model name where it is read (options.check_model)."""
    from robustbench_sfm.errors import InputError
    from robustbench_sfm.options import ExecutionOptions, RunOptions, check_model

    with pytest.raises(InputError, match="unknown dataset 'kiti'"):
        RunOptions(model="monodepth2", data="kiti:/x")
    with pytest.raises(InputError, match="synthetic:HxW"):
        RunOptions(model="monodepth2", data="synthetic:big")
    with pytest.raises(InputError, match="unknown suite"):
        RunOptions(model="monodepth2", suite="corruption")
    with pytest.raises(InputError, match="--eps: suite 'corruptions' has no attacks"):
        RunOptions(model="monodepth2", suite="corruptions", eps="4")
    with pytest.raises(InputError, match="--corruptions"):
        RunOptions(model="monodepth2", suite="corruptions", corruptions="fogg")
    with pytest.raises(InputError, match="--jobs is for the local executor"):
        ExecutionOptions(executor="ray", jobs=2)
    with pytest.raises(InputError, match="--address needs --executor ray"):
        ExecutionOptions(address="auto")
    with pytest.raises(InputError, match="unknown model 'monodepth3'"):
        check_model(RunOptions(model="monodepth3"))
