"""A card is what it says it is: identity from the content measured (weights,
files), cards that agree with themselves, one paired difference, options
and adapter outputs checked at the door."""
import json
import os
import sys
import warnings

import numpy as np
import pytest
import torch
from conftest import run_cli
from PIL import Image
from test_data_ddad_folder import POINTS as DDAD_POINTS
from test_data_ddad_folder import write_ddad, write_folder
from test_data_kitti import DATE, DRIVE, POINTS, write_kitti, write_odom

import robustbench_sfm as rb
from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.data import open_dataset
from robustbench_sfm.digests import FileHashCache, files_sha256, weights_sha256
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness.runner import benchmark


class Net(torch.nn.Module):
    """A plugin network: depth = softplus(conv(image)) + 1 (positive, image dependent)."""

    def __init__(self, seed=0):
        super().__init__()
        torch.manual_seed(seed)
        self.conv = torch.nn.Conv2d(3, 1, 3, padding=1)

    def forward(self, x):
        return torch.nn.functional.softplus(self.conv(x)) * 10 + 1


def plugin(net, **kw):
    return rb.CallableAdapter(depth=net, modules=[net], input_size=(96, 320), **kw)


def run(model, tmp_path, **kw):
    """The clean card of a 4-image run: key, rmse, path, and whether the results folder already held it."""
    from robustbench_sfm.harness.plan import plan_run

    kw = {"results": str(tmp_path / "r"), "limit": 4, **kw}
    skipped = bool(plan_run(model, "clean", progress=False, **kw).done)
    df = benchmark(model, "clean", progress=False, **kw)
    key = df["key"].iloc[0]
    return {"key": key, "rmse": float(df["rmse"].iloc[0]), "skipped": skipped,
            "path": R.find_card(kw["results"], key)}


# ------------------------------------------------------------------ model identity from the weights
def test_changing_one_weight_of_a_plugin_measures_its_card_again(tmp_path):
    net = Net()
    first = run(plugin(net), tmp_path)
    again = run(plugin(net), tmp_path)
    assert again["skipped"] and again["rmse"] == first["rmse"]
    with torch.no_grad():
        net.conv.bias += 0.5  # one weight
    changed = run(plugin(net), tmp_path)
    assert not changed["skipped"]
    assert changed["rmse"] != first["rmse"]
    keys = {c["key"] for c in R.load_cards_list(tmp_path / "r")}
    assert len(keys) == 2
    # the same adapter object, changed in place between two runs (a notebook), is seen too
    adapter = plugin(net)
    a = run(adapter, tmp_path)
    with torch.no_grad():
        net.conv.weight[0, 0, 0, 0] += 1.0
    b = run(adapter, tmp_path)
    assert not b["skipped"] and b["rmse"] != a["rmse"]


def test_two_default_named_callables_without_tensors_never_share_a_card(tmp_path):
    red = rb.CallableAdapter(depth=lambda x: x[:, :1] * 30 + 1, input_size=(96, 320))
    blue = rb.CallableAdapter(depth=lambda x: 31 - x[:, 2:] * 30, input_size=(96, 320))
    with pytest.warns(UserWarning, match="fingerprint") as caught:
        a = run(red, tmp_path)
        b = run(blue, tmp_path)
        a2 = run(red, tmp_path)
    assert sum("fingerprint" in str(w.message) for w in caught) == 1  # warned once, naming the fix
    assert a["rmse"] != b["rmse"]
    assert a2["rmse"] == a["rmse"] and not a2["skipped"]  # always measured
    card = R.load_cards_list(tmp_path / "r")[0]
    assert card["model"]["identity"] == "unverified" and card["model"]["weights_sha256"] is None


def test_a_declared_fingerprint_identifies_a_callable(tmp_path):
    def fn(x):
        return torch.full_like(x[:, :1], 5.0)
    v1 = run(rb.CallableAdapter(depth=fn, input_size=(96, 320), fingerprint="v1"), tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a fingerprint: no warning
        again = run(rb.CallableAdapter(depth=fn, input_size=(96, 320), fingerprint="v1"), tmp_path)
        v2 = run(rb.CallableAdapter(depth=fn, input_size=(96, 320), fingerprint="v2"), tmp_path)
    assert again["skipped"] and not v2["skipped"]
    card = next(c for c in R.load_cards_list(tmp_path / "r") if c["key"] == v1["key"])
    assert card["model"]["identity"] == "fingerprint+config"  # what it declares of its sizes is identity too


def test_the_weights_digest_covers_names_dtypes_shapes_bytes_and_buffers():
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))
    base, how = weights_sha256([net])
    assert how == "weights" and len(base) == 64
    assert weights_sha256([net])[0] == base  # deterministic
    twin = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.BatchNorm2d(4))
    twin.load_state_dict(net.state_dict())
    assert weights_sha256([twin])[0] == base  # the same tensors, another object
    twin[1].running_mean += 1e-3  # a buffer
    assert weights_sha256([twin])[0] != base
    assert weights_sha256([net.double()])[0] != base  # a dtype
    assert weights_sha256([net], "v1")[0] not in (base, weights_sha256([net], "v2")[0])
    assert weights_sha256([], None) == (None, "unverified")


def test_two_random_weight_seeds_give_two_cards_and_one_seed_one(tmp_path):
    folder = write_folder(tmp_path / "data")
    results = str(tmp_path / "r")
    args = ["run", "--model", "monodepth2", "--data", f"folder:{folder}", "--random-weights", "--results", results,
            "--quiet"]
    assert main(args) == 0 and main(args + ["--seed", "1"]) == 0
    cs = R.load_cards_list(results)
    assert len(cs) == 2 and len({c["model"]["weights_sha256"] for c in cs}) == 2
    assert len({c["metrics"]["rmse"] for c in cs}) == 2
    assert main(args) == 0 and len(R.load_cards_list(results)) == 2  # seed 0 again: found, not re-drawn


def test_a_committed_card_names_shipped_weights_relative_to_the_package(tmp_path):
    from robustbench_sfm.loader import portable_path
    from robustbench_sfm.training import demo_zoo

    df = run("monodepth2", tmp_path)
    card = R.read_card(df["path"])
    assert card["model"]["checkpoint"] == "package:robustbench_sfm/training/demo_weights/monodepth2.safetensors"
    assert card["model"]["weights"] == "demo" and card["model"]["identity"] == "weights"
    assert card["model"]["checkpoint_sha256"] == demo_zoo.SHIPPED["monodepth2"].sha256  # provenance stays
    root = str(demo_zoo.SHIPPED_DIR.parents[2])
    assert root not in json.dumps({k: v for k, v in card.items() if k != "dataset"})
    assert portable_path("/some/where/else.pth") == "/some/where/else.pth"


def test_every_committed_demo_card_was_made_by_its_suites_current_version_from_the_shipped_weights():
    """The demo leaderboard answers what the code measures now: a card left from an older version of its suite
    (another budget, another schedule) or from other weights beside the current ones would be rendered as if
    current (two worst-case cards at eps 4 from suite v2 sat beside v3 ones until this test)."""
    from conftest import ROOT

    from robustbench_sfm.models.zoo import WEIGHTS_OF
    from robustbench_sfm.suites import SUITES
    from robustbench_sfm.training import demo_zoo

    cards_ = R.load_cards_list(ROOT / "reports" / "demo" / "results")
    assert len(cards_) > 300
    old = sorted({(c["model"]["name"], c["suite"]["name"], c["suite"]["version"]) for c in cards_
                  if c["suite"]["version"] != SUITES[c["suite"]["name"]].version})
    assert not old, f"cards from an older suite version (rerun reports/make_demo.sh for them): {old}"
    foreign = sorted({c["model"]["name"] for c in cards_ if c["model"]["checkpoint_sha256"]
                      != demo_zoo.SHIPPED[WEIGHTS_OF.get(c["model"]["name"], c["model"]["name"])].sha256})
    assert not foreign, f"cards from weights other than the shipped ones: {foreign}"


# ------------------------------------------------------------------ data identity from the files
def test_the_data_key_follows_the_bytes_of_the_files_the_split_reads(tmp_path):
    folder = write_folder(tmp_path / "mine")
    ck = rb.create_model("monodepth2").save(tmp_path / "md2.safetensors")
    kw = dict(data=f"folder:{folder}", checkpoint=str(ck))
    first = run("monodepth2", tmp_path, **kw)
    card = R.read_card(first["path"])
    assert card["dataset"]["n_files"] == 7 and len(card["dataset"]["files_sha256"]) == 64
    assert bool(run("monodepth2", tmp_path, **kw)["skipped"])
    img = folder / "images" / "f001.png"
    arr = np.asarray(Image.open(img)).copy()
    arr[0, 0, 0] ^= 1  # one bit of one image
    Image.fromarray(arr).save(img)
    again = run("monodepth2", tmp_path, **kw)
    assert not again["skipped"] and again["key"] != first["key"]


def test_an_unchanged_replan_hashes_no_file_and_a_touched_file_is_hashed_again(tmp_path):
    root = write_folder(tmp_path / "mine")
    ds = open_dataset(f"folder:{root}")
    cache = FileHashCache(tmp_path / "digests.sqlite")
    d1 = files_sha256(root, ds.files(), cache)
    assert cache.hashed == 7
    again = FileHashCache(tmp_path / "digests.sqlite")  # a new process: the SQLite file remembers
    assert files_sha256(root, ds.files(), again) == d1 and again.hashed == 0
    k = root / "K.txt"
    k.write_text("90 0 50\n0 91 40\n0 0 1 \n")  # size changes
    assert files_sha256(root, ds.files(), again) != d1 and again.hashed == 1
    # the same content elsewhere has the same digest (relative paths)
    import shutil

    moved = shutil.copytree(root, tmp_path / "copy" / "mine")
    assert files_sha256(moved, open_dataset(f"folder:{moved}").files(), again) == files_sha256(root, ds.files(), again)


def _opened_by(fn):
    """The files a call opens (audit hook 'open'; numpy's fromfile and PIL included)."""
    seen = []
    active = [True]

    def hook(event, args):
        if active[0] and event == "open" and (isinstance(args[0], (str, bytes)) or hasattr(args[0], "__fspath__")):
            seen.append(str(args[0]) if not isinstance(args[0], bytes) else args[0].decode())
    sys.addaudithook(hook)
    try:
        fn()
    finally:
        active[0] = False
    return seen


@pytest.mark.parametrize("kind", ["kitti", "kitti-annotated", "kitti-odom", "ddad", "folder"])
def test_the_files_of_a_split_are_every_file_its_samples_read(tmp_path, kind):
    """The digest must cover what the numbers come from: every file a sample
    opens is in the dataset's files()."""
    from pathlib import Path

    if kind.startswith("kitti") and kind != "kitti-odom":
        root = write_kitti(tmp_path / "k", POINTS)
        split = tmp_path / "files.txt"
        split.write_text(f"{DATE}/{DRIVE} 1 l\n{DATE}/{DRIVE} 0 r\n")
        if kind == "kitti-annotated":
            gt = root / DATE / DRIVE / "proj_depth" / "groundtruth"
            for cam in ("image_02", "image_03"):
                (gt / cam).mkdir(parents=True)
                for f in (0, 1):
                    Image.fromarray(np.full((40, 60), 2560, np.uint16)).save(gt / cam / f"{f:010d}.png")
        ds = open_dataset(f"kitti:{root}", "eigen_benchmark" if kind == "kitti-annotated" else "test",
                          split_file=str(split))
    elif kind == "kitti-odom":
        ds = open_dataset(f"kitti-odom:{write_odom(tmp_path / 'o')}", "09")
    elif kind == "ddad":
        ds = open_dataset(f"ddad:{write_ddad(tmp_path / 'd')}", "val")
    else:
        ds = open_dataset(f"folder:{write_folder(tmp_path / 'f')}")
    listed = {Path(p).resolve() for p in ds.files()}
    opened = _opened_by(lambda: [ds[i] for i in range(len(ds))])
    read = {Path(p).resolve() for p in opened if Path(p).is_file() and str(tmp_path) in str(Path(p).resolve())}
    assert read and read <= listed, sorted(map(str, read - listed))
    assert DDAD_POINTS is not None


def fog_suite():
    from robustbench_sfm.suites import Perturbation, Suite

    return Suite("fog-only", "1", "fog at two severities",
                 tuple(Perturbation("corruption", "fog", float(v), {}) for v in (1, 2)))


def _stored_tree(root, value):
    """RoboDepth's layout for 2 synthetic samples, fog@1 and fog@2, every pixel ``value``."""
    ds = open_dataset("synthetic", "test", size=(96, 320))
    for level in (1, 2):
        for i in range(2):
            p = root / "fog" / str(level) / (ds[i].id.split("/", 1)[1] + ".png")
            p.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(np.full((96, 320, 3), value + level, np.uint8)).save(p)
    return root


def test_two_trees_with_one_folder_name_give_two_cards_and_a_replan_rehashes_nothing(tmp_path):
    from robustbench_sfm import digests
    from robustbench_sfm.harness.plan import plan_run

    a = _stored_tree(tmp_path / "a" / "kitti_c", 90)
    b = _stored_tree(tmp_path / "b" / "kitti_c", 200)
    kw = dict(results=str(tmp_path / "r"), limit=2, progress=False)
    ra = benchmark("monodepth2", fog_suite(), corrupted_from=str(a), **kw)
    rb_ = benchmark("monodepth2", fog_suite(), corrupted_from=str(b), **kw)
    fa, fb = (df[df["perturbation"] == "fog"].sort_values("level") for df in (ra, rb_))
    assert len(fa) == len(fb) == 2 and set(fa["key"]).isdisjoint(fb["key"])
    assert (fa["rmse"].to_numpy() != fb["rmse"].to_numpy()).all()
    cache = digests.default_cache()
    before = cache.hashed
    plan = plan_run("monodepth2", fog_suite(), corrupted_from=str(a), progress=False, **{
        k: v for k, v in kw.items() if k != "progress"})
    assert cache.hashed == before  # an unchanged re-plan reads no file again
    assert {j.key for j in plan.jobs if j.perturbation.name == "fog"} == set(fa["key"])
    stored = {j.perturbation.params["stored"] for j in plan.jobs if j.perturbation.name == "fog"}
    assert len(stored) == 2 and all(s.startswith("tree:") and "kitti_c" not in s for s in stored)
    # where a job reads the tree is a locator: the jobs carry it, no card does
    assert {j.perturbation.locators["stored_root"] for j in plan.jobs if j.perturbation.name == "fog"} == {
        str(a.resolve())}
    for path in R.iter_card_files(tmp_path / "r"):
        assert str(tmp_path) not in path.read_text(), f"{path.name} names a folder of this machine"


def test_a_stored_tree_missing_a_sample_is_refused_before_any_compute(tmp_path):
    a = _stored_tree(tmp_path / "kitti_c", 90)
    next((a / "fog" / "2").rglob("*.png")).unlink()
    with pytest.raises(InputError, match="fog/2/ has no image of sample"):
        benchmark("monodepth2", fog_suite(), corrupted_from=str(a), results=str(tmp_path / "r"), limit=2,
                  progress=False)
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ cards that agree with themselves
@pytest.fixture
def measured(tmp_path):
    df = run("monodepth2", tmp_path)
    return tmp_path, df["path"]


def test_a_card_with_an_edited_headline_or_n_is_damaged_everywhere(measured, capsys):
    tmp_path, path = measured
    from pathlib import Path

    path = Path(path)
    good = json.loads(path.read_text())
    raised = json.loads(json.dumps(good))
    raised["metrics"]["rmse"] += 5.0
    path.write_text(json.dumps(raised))
    with pytest.raises(cards.CardError, match="rmse.*mean of its 4 per-image values"):
        R.read_card(path)
    results = str(tmp_path / "r")
    assert main(["compare", "--results", results, "monodepth2", "monodepth2"]) == 2
    assert main(["check", "--results", results, "--save-baseline", str(tmp_path / "b.json")]) == 2
    assert main(["report", "--results", results, "--out", str(tmp_path / "rep")]) == 2  # its only card: nothing left
    assert "skipped unreadable card" in capsys.readouterr().err
    again = run("monodepth2", tmp_path)  # run: measured again, the damaged card replaced
    assert not again["skipped"] and R.read_card(path)["metrics"]["rmse"] == good["metrics"]["rmse"]
    n = json.loads(json.dumps(good))
    n["per_image"]["n"] = 7
    path.write_text(json.dumps(n))
    with pytest.raises(cards.CardError, match="per_image.n is 7, but"):
        R.read_card(path)


# ------------------------------------------------------------------ one paired difference
def _card(model, values, level=None):
    v = np.asarray(values, dtype=float)
    ids = [f"d/s/{i}" for i in range(len(v))]
    return cards.make_card(
        model={"name": model, "weights_sha256": model * 8}, dataset={"name": "d", "split": "test"},
        perturbation={"kind": "clean" if level is None else "corruption", "name": "clean" if level is None else "fog",
                      "level": level},
        protocol={"name": "p", "version": "p:1;suite:1"}, seed=0, suite={"name": "s", "version": "1"},
        metrics={"rmse": float(np.nanmean(v))}, n_images=int(np.isfinite(v).sum()),
        extra={"per_image": {"encoding": cards.ENCODING, "n": len(v), "ids_sha256": cards.ids_sha256(ids),
                             "metrics": {"rmse": cards.encode(v)}}})


def test_the_paired_difference_is_the_mean_over_the_images_both_scored():
    from robustbench_sfm.reporting import gate
    from robustbench_sfm.reporting.evidence import Evidence, paired_difference

    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.lognormal(1, 0.5, 40), rng.lognormal(1.1, 0.5, 40)
        a[rng.random(40) < 0.2] = np.nan
        b[rng.random(40) < 0.2] = np.nan
        both = np.isfinite(a) & np.isfinite(b)
        want = float(np.mean(a[both] - b[both]))
        ca, cb = _card("aa", a), _card("bb", b)
        d = Evidence([ca, cb]).difference(ca["key"], cb["key"], "rmse")
        assert d.estimate == pytest.approx(want, rel=1e-12) and d.n == 40
        assert paired_difference(ca, cb, "rmse").estimate == pytest.approx(want, rel=1e-12)
        iv = gate.noise_interval(gate._entry(cb), gate._entry(ca), "rmse")  # current a, baseline b
        assert iv.estimate == pytest.approx(want, rel=1e-12) and iv.lo < want < iv.hi
    a = np.array([1.0, 2.0, np.nan, 4.0, 10.0, 3.0])
    b = np.array([np.nan, 1.0, 1.0, 1.0, 1.0, 1.0])
    ca, cb = _card("aa", a), _card("bb", b)
    assert Evidence([ca, cb]).difference(ca["key"], cb["key"], "rmse").estimate == pytest.approx(3.75)  # not 3.0 - 1.0


def test_compare_pairs_cards_of_one_suite_version_one_pair_per_question(tmp_path):
    """Clean cards of two suite versions on the same images answer one question: compare pairs A's and B's of
    the same version (never across versions), one pair (the rule of reporting/choice.py), as the report would."""
    from robustbench_sfm.reporting.compare import compare_models

    out = []
    for model, shift in (("aa", 0.0), ("bb", 1.0)):
        for version in ("1", "2"):
            c = _card(model, np.arange(1.0, 11.0) + shift + (0.5 if version == "2" else 0.0))
            c["protocol"]["version"] = f"p:1;suite:{version}"
            c["suite"] = {"name": f"s{version}", "version": version}
            c["key"] = cards.job_key(**cards.identity(c))
            out.append(c)
    for c in out[:3]:  # bb has only its suite-1 card: the pair is of suite 1
        R.write_card(c, tmp_path)
    result = compare_models(str(tmp_path), "aa", "bb", resamples=200)
    assert len(result["rows"]) == 1 and result["rows"][0]["suite"] == "s1 v1"
    assert result["rows"][0]["difference"].estimate == pytest.approx(-1.0)


# ------------------------------------------------------------------ options checked at parse time
@pytest.mark.parametrize("flag,value,range_", [
    ("--limit", "-3", ">= 1"), ("--limit", "0", ">= 1"), ("--threads", "0", ">= 1"), ("--batch-size", "0", ">= 1"),
    ("--jobs", "0", ">= 1"), ("--severities", "7", "severity"), ("--eps", "300", "(0, 255]"),
    ("--workers", "-1", ">= 0"), ("--limit", "x", ">= 1"),
])
def test_every_bad_option_value_exits_2_naming_its_flag(flag, value, range_, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--model", "monodepth2", "--suite", "corruptions", flag, value, "--results", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {flag}" in err and range_ in err
    assert not list(tmp_path.iterdir())


def test_bad_option_values_are_refused_by_benchmark_and_sweep_files_too(tmp_path):
    with pytest.raises(InputError, match=r"--limit \(limit\): expected an integer >= 1, got -3"):
        benchmark("monodepth2", "clean", limit=-3, results=str(tmp_path / "r"))
    with pytest.raises(InputError, match=r"--threads \(threads\): expected an integer >= 1, got 0"):
        benchmark("monodepth2", "clean", threads=0, results=str(tmp_path / "r"))
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'results = "{tmp_path / "r"}"\nsuites = ["clean"]\nbatch_size = 0\n'
                     '[[models]]\nname = "monodepth2"\n')
    assert main(["sweep", str(sweep), "--quiet"]) == 2
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ the adapter contract at the boundary
def test_a_wrong_shape_plugin_exits_2_with_one_line(tmp_path, capsys):
    mod = tmp_path / "badplugin.py"
    mod.write_text("import torch\nimport robustbench_sfm as rb\n"
                   "def flat(checkpoint=None):\n"
                   "    return rb.CallableAdapter(depth=lambda x: x.mean(dim=(0, 1)), input_size=(96, 320),"
                   " fingerprint='flat')\n"
                   "def nan(checkpoint=None):\n"
                   "    return rb.CallableAdapter(depth=lambda x: x[:, :1] * float('nan'), input_size=(96, 320),"
                   " fingerprint='nan')\n"
                   "def boom(checkpoint=None):\n"
                   "    def f(x):\n        raise RuntimeError('shape mismatch in my decoder')\n"
                   "    return rb.CallableAdapter(depth=f, input_size=(96, 320), fingerprint='boom')\n")
    sys.path.insert(0, str(tmp_path))
    try:
        results = str(tmp_path / "r")
        assert main(["run", "--model", "badplugin:flat", "--limit", "8", "--results", results, "--quiet"]) == 2
        full = capsys.readouterr().err
        err = full.strip().splitlines()[-1]  # (a fresh cache says it renders the split first)
        assert "Traceback" not in full and err.startswith("rbsfm run: error: model badplugin:flat")
        assert "badplugin:flat" in err and "returned (96, 320)" in err and "expected a tensor (2, 1, 96, 320)" in err
        assert main(["run", "--model", "badplugin:nan", "--limit", "8", "--results", results, "--quiet"]) == 2
        assert "non-finite" in capsys.readouterr().err
        assert main(["run", "--model", "badplugin:boom", "--limit", "8", "--results", results, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "RuntimeError: shape mismatch in my decoder" in err and "Traceback" not in err
        assert main(["run", "--model", "badplugin:boom", "--limit", "8", "--results", results, "--debug"]) == 2
        assert "Traceback" in capsys.readouterr().err
        assert not (tmp_path / "r").exists()
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("badplugin", None)


def test_pose_and_intrinsics_shapes_are_checked():
    from robustbench_sfm.measure.contract import AdapterContractError, check_intrinsics, check_pose

    check_pose("m", torch.eye(4).expand(2, 4, 4), 2)
    with pytest.raises(AdapterContractError, match="6-vector.*transformation_from_parameters"):
        check_pose("m", torch.zeros(2, 6), 2)
    with pytest.raises(AdapterContractError, match=r"returned \(4, 4\); expected a tensor \(2, 4, 4\)"):
        check_pose("m", torch.eye(4), 2)
    with pytest.raises(AdapterContractError, match="B×3×3"):
        check_intrinsics("m", torch.eye(3)[None], 2)


def test_a_plain_function_may_return_bxhxw():
    adapter = rb.CallableAdapter(depth=lambda x: x.mean(dim=1) + 1, input_size=(96, 320))
    assert tuple(adapter.depth(torch.rand(2, 3, 96, 320)).shape) == (2, 1, 96, 320)


@pytest.mark.parametrize("content,message", [
    (b"\x13\x37" * 5000, "not a PyTorch file"),
    (b"<html><body>404</body></html>", "HTML page"),
    (b"PK\x03\x04" + b"\0" * 500, "not a complete zip archive"),
    (b"\x80\x02" + bytes(range(256)) * 20, "its pickle is damaged or not a checkpoint"),
])
def test_checkpoint_errors_say_what_is_wrong_and_never_suggest_unsafe_loading(tmp_path, content, message):
    path = tmp_path / "weights.ckpt"
    path.write_bytes(content)
    for name in ("tt_deit", "monodepth2"):
        with pytest.raises(InputError) as exc:
            rb.create_model(name, checkpoint=str(path))
        assert message in str(exc.value) and "weights_only" not in str(exc.value)


def test_a_pickled_module_is_refused_naming_its_class(tmp_path):
    path = tmp_path / "full.pth"
    torch.save(torch.nn.Linear(2, 2), path)
    with pytest.raises(InputError) as exc:
        rb.create_model("monodepth2", checkpoint=str(path))
    assert "class torch.nn.modules.linear.Linear" in str(exc.value) and "weights_only" not in str(exc.value)


# ------------------------------------------------------------------ your own model, from its own folder
def test_the_guides_own_model_runs_as_written_from_its_folder_without_pythonpath(tmp_path, rbsfm_env):
    from conftest import ROOT, run_cli

    guide = (ROOT / "docs" / "GUIDE.md").read_text()
    code = guide.split("<!-- own-model -->\n```python\n", 1)[1].split("```", 1)[0]
    assert len([line for line in code.splitlines() if line.strip() and not line.lstrip().startswith("#")]) <= 10
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "mymodel.py").write_text(code)
    env = {k: v for k, v in rbsfm_env.items() if k != "PYTHONPATH"}
    import subprocess
    from pathlib import Path

    script = Path(sys.executable).with_name("rbsfm")  # the console script: unlike `python -m`, no cwd on sys.path
    for spec in ("mymodel.py:factory", "mymodel:factory"):
        r = subprocess.run([str(script), "run", "--model", spec, "--suite", "clean", "--limit", "2", "--results", "r",
                            "--quiet"], env=env, cwd=folder, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
    cs = R.load_cards_list(folder / "r")
    assert len(cs) == 1 and cs[0]["model"]["name"] == "mymodel" and cs[0]["model"]["identity"] == "weights+config+code"
    r = run_cli(["run", "--model", "nothere.py:factory", "--results", "r"], env=env, cwd=folder)
    assert r.returncode == 2 and "no file" in r.stderr and str(folder) in r.stderr


def test_compare_says_how_many_each_way_in_suite_order_and_names_an_unknown_metric(tmp_path):
    from robustbench_sfm.reporting.compare import compare_models, render

    rng = np.random.default_rng(0)
    for model, shift in (("aa", 0.0), ("bb", 1.0)):
        base = rng.lognormal(1.5, 0.2, 40)
        for name, level, extra in (("clean", None, 0.0), ("fog", 5.0, 0.5), ("brightness", 5.0, 0.0)):
            c = _card(model, base + (shift if name != "brightness" else 0.0) + extra, level)
            c["perturbation"]["name"] = name
            c["suite"] = {"name": "corruptions", "version": "1"}
            c["key"] = cards.job_key(**cards.identity(c))
            R.write_card(c, tmp_path)
    result = compare_models(str(tmp_path), "aa", "bb", resamples=500)
    assert [r["perturbation"] for r in result["rows"]] == ["clean", "fog", "brightness"]  # the suite's order
    text = render(result)
    assert "aa better on 2, worse on 0, 1 within noise" in text
    with pytest.raises(InputError, match="unknown metric 'rmsee'.*Did you mean 'rmse'"):
        compare_models(str(tmp_path), "aa", "bb", "rmsee")


def test_benchmark_returns_intervals_and_the_api_reports_and_compares(tmp_path):
    df = benchmark("monodepth2", "clean", results=str(tmp_path / "r"), limit=8, progress=False)
    row = df.iloc[0]
    assert row["rmse_lo"] < row["rmse"] < row["rmse_hi"] and row["a1_lo"] <= row["a1"] <= row["a1_hi"]
    written = rb.report(str(tmp_path / "r"), str(tmp_path / "rep"))
    assert any(str(p).endswith("leaderboard.md") for p in written)
    same = rb.compare("monodepth2", "monodepth2", results=str(tmp_path / "r"))
    assert same["rows"][0]["difference"].estimate == 0.0


def test_warnings_are_one_line_for_a_person(capsys):
    import warnings

    from robustbench_sfm.cli import _one_line_warning

    assert _one_line_warning("damaged card x.json", UserWarning, "/a/b.py", 12) == \
        "rbsfm: warning: damaged card x.json\n"
    old = warnings.formatwarning
    try:
        main(["suites"])  # main installs it for the run
        assert warnings.formatwarning is _one_line_warning
    finally:
        warnings.formatwarning = old


def test_models_carry_their_metadata_onto_cards_and_the_page(tmp_path):
    from robustbench_sfm.registry import register_model, unregister_model

    df = run("monodepth2", tmp_path)
    card = R.read_card(df["path"])
    assert card["model"]["meta"]["venue"] == "ICCV 2019" and "ResNet-18" in card["model"]["meta"]["architecture"]

    @register_model(name="meta_plugin", paper="My Depth (Doe et al.)", venue="arXiv 2026", architecture="a conv",
                    training_data="my garage")
    def meta_plugin(checkpoint=None):
        net = Net()
        return rb.CallableAdapter(depth=net, modules=[net], input_size=(96, 320))

    try:
        other = run("meta_plugin", tmp_path)
        assert R.read_card(other["path"])["model"]["meta"] == {"paper": "My Depth (Doe et al.)", "venue": "arXiv 2026",
                                                               "architecture": "a conv", "training_data": "my garage"}
        assert main(["report", "--results", str(tmp_path / "r"), "--out", str(tmp_path / "rep")]) == 0
        page = (tmp_path / "rep" / "index.html").read_text()
        assert "My Depth (Doe et al.)" in page and "my garage" in page and "ICCV 2019" in page
    finally:
        unregister_model("meta_plugin")


def test_the_page_reads_a_models_facts_from_its_cards_alone(tmp_path):
    df = run("monodepth2", tmp_path)
    card = R.read_card(df["path"])
    del card["model"]["meta"]  # as the cards measured before cards carried metadata: the page says nothing
    R.write_card(card, tmp_path / "r")
    assert main(["report", "--results", str(tmp_path / "r"), "--out", str(tmp_path / "rep")]) == 0
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Digging Into Self-Supervised" not in page


# ------------------------------------------------------------------ identity covers what computes (issue 44.4)
PLUGIN = '''import torch

import robustbench_sfm as rb


def make(checkpoint=None):
    torch.manual_seed(0)
    net = torch.nn.Conv2d(3, 1, 3, padding=1)

    def depth(x):
        return 1.0 + 20.0 * torch.sigmoid(net(x)) * SCALE

    return rb.CallableAdapter(depth=depth, modules=[net], input_size=SIZE)


SCALE = {scale}
SIZE = {size}
'''


def test_a_plugins_source_and_its_declared_sizes_are_part_of_its_identity(tmp_path):
    """A plugin loaded from a file: its forward pass changed (same tensors) or its input size changed (same
    tensors) is another model, measured again; the same file again is the same model, found again."""
    plugin = tmp_path / "plug.py"
    results = str(tmp_path / "r")

    def measure(scale, size):
        plugin.write_text(PLUGIN.format(scale=scale, size=size))
        import sys

        sys.modules.pop("rbsfm_plugin_plug", None)
        return run(f"{plugin}:make", tmp_path, results=results)

    first = measure(1.0, (96, 320))
    assert R.read_card(first["path"])["model"]["identity"] == "weights+config+code"
    assert measure(1.0, (96, 320))["skipped"]  # the same source, the same tensors: found again
    other_code = measure(0.5, (96, 320))
    assert not other_code["skipped"] and other_code["key"] != first["key"] and other_code["rmse"] != first["rmse"]
    other_size = measure(1.0, (64, 192))
    assert not other_size["skipped"] and len({first["key"], other_code["key"], other_size["key"]}) == 3


def test_a_synthetic_render_size_is_measured_as_named_and_the_card_says_so(tmp_path):
    """`--data synthetic:192x640` for a 96x320 model: the world is rendered at 192x640 and read resized (as
    any data of another size), and the card says 192x640: before it recorded 192x640 and held 96x320 data."""
    named = run("monodepth2", tmp_path, data="synthetic:192x640")
    card = R.read_card(named["path"])
    assert card["dataset"]["size"] == [192, 640] and card["dataset"]["name"].endswith("@192x640")
    default = run("monodepth2", tmp_path)
    assert default["key"] != named["key"] and default["rmse"] != named["rmse"]
    assert R.read_card(default["path"])["dataset"]["size"] == [96, 320]


def test_a_file_rewritten_with_its_size_and_mtime_restored_is_read_again_and_rehash_reads_all(tmp_path):
    root = write_folder(tmp_path / "mine")
    first = run("monodepth2", tmp_path, data=f"folder:{root}", checkpoint="demo")
    depth = next((root / "depth").iterdir())
    st = depth.stat()
    arr = np.load(depth)
    arr[0, 0] += 1.0  # the same size, other bytes
    np.save(depth, arr)
    os.utime(depth, ns=(st.st_atime_ns, st.st_mtime_ns))  # the mtime set back; the ctime cannot be
    assert depth.stat().st_size == st.st_size and depth.stat().st_mtime_ns == st.st_mtime_ns
    again = run("monodepth2", tmp_path, data=f"folder:{root}", checkpoint="demo")
    assert not again["skipped"] and again["key"] != first["key"]  # the stale card was served before
    cache = FileHashCache(tmp_path / "digests.sqlite")
    ds = open_dataset(f"folder:{root}")
    files_sha256(root, ds.files(), cache)
    rehashing = FileHashCache(tmp_path / "digests.sqlite", rehash=True)
    files_sha256(root, ds.files(), rehashing)
    assert rehashing.hashed == len(ds.files())  # --rehash: every file read, whatever the cache says
    r = run_cli(["run", "--help"])
    assert "--rehash" in r.stdout
