"""Results that cannot be silently wrong: explicit weights, damaged cards
handled by every command, one listing per run, several writers on one folder."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import ROOT, md_table
from PIL import Image

import robustbench_sfm as rb
from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.errors import InputError
from robustbench_sfm.files import file_sha256
from robustbench_sfm.harness.runner import benchmark


@pytest.fixture
def folder_data(tmp_path):
    root = tmp_path / "mydata"
    (root / "images").mkdir(parents=True)
    (root / "depth").mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        Image.fromarray(rng.integers(0, 255, (48, 160, 3), dtype=np.uint8)).save(root / "images" / f"{i:03d}.png")
        np.save(root / "depth" / f"{i:03d}.npy", np.full((48, 160), 12.0, np.float32))
    return f"folder:{root}"


@pytest.fixture
def ckpt(tmp_path):
    # not seed 0: --random-weights draws from the run's seed, and the same tensors are the same model
    torch.manual_seed(123)
    return rb.create_model("monodepth2").save(tmp_path / "md2.safetensors")


# ------------------------------------------------------------------ weights are explicit
def test_bundled_model_on_real_data_without_checkpoint_is_an_input_error(folder_data, tmp_path, capsys):
    code = main(["run", "--model", "monodepth2", "--data", folder_data, "--results", str(tmp_path / "r")])
    assert code == 2
    err = capsys.readouterr().err
    assert "--checkpoint" in err and "random" in err and "--random-weights" in err
    assert not (tmp_path / "r").exists()  # nothing measured, nothing written


def test_random_weights_are_opt_in_labelled_and_never_ranked(folder_data, tmp_path, ckpt):
    results = tmp_path / "r"
    assert main(["run", "--model", "monodepth2", "--data", folder_data, "--random-weights",
                 "--results", str(results)]) == 0
    card = R.load_cards_list(results)[0]
    assert card["model"]["weights"] == "random" and card["model"]["checkpoint_sha256"] is None
    assert main(["run", "--model", "monodepth2", "--data", folder_data, "--checkpoint", str(ckpt),
                 "--results", str(results)]) == 0
    assert main(["report", "--results", str(results), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    board = md_table(md, "leaderboard")
    assert board.count("| monodepth2 (") == 1  # the checkpoint's row only
    assert "## Not ranked" in md and "random weights" in md
    assert main(["check", "--results", str(results), "--save-baseline", str(tmp_path / "b.json")]) == 0
    baseline = json.loads((tmp_path / "b.json").read_text())
    assert [e["weights"] for e in baseline["entries"]] == ["checkpoint"]
    assert baseline["excluded"][0]["reason"].startswith("random weights")


def test_random_weights_and_checkpoint_exclude_each_other(folder_data, ckpt, tmp_path):
    with pytest.raises(InputError, match="exclude"):
        benchmark("monodepth2", "clean", folder_data, checkpoint=str(ckpt), random_weights=True,
                  results=str(tmp_path))


def test_demo_checkpoint_elsewhere_only_when_named(folder_data, tmp_path):
    from robustbench_sfm.training.demo_zoo import demo_checkpoint

    path = demo_checkpoint("monodepth2")  # the shipped file
    df = benchmark("monodepth2", "clean", folder_data, checkpoint="demo", results=str(tmp_path), progress=False)
    card = R.load_cards_list(tmp_path)[0]
    assert card["model"]["weights"] == "demo" and card["model"]["checkpoint_sha256"] == file_sha256(path)
    assert df.loc[0, "weights"] == "demo"
    with pytest.raises(InputError, match="not a bundled model"):
        benchmark(lambda_model(), "clean", folder_data, checkpoint="demo", results=str(tmp_path))


def lambda_model():
    @rb.register_model(name="trust_plugin", overwrite=True)
    def trust_plugin(checkpoint=None, **kw):
        return rb.CallableAdapter(depth=lambda x: 1.0 + x.mean(1, keepdim=True), input_size=(48, 160))

    return "trust_plugin"


def test_plugin_models_keep_their_own_weights(folder_data, tmp_path):
    benchmark(lambda_model(), "clean", folder_data, results=str(tmp_path), progress=False)
    assert R.load_cards_list(tmp_path)[0]["model"]["weights"] == "plugin"


# ------------------------------------------------------------------ damaged cards
@pytest.fixture
def two_cards(tmp_path, ckpt):
    results = tmp_path / "r"
    benchmark("monodepth2", "clean", checkpoint=str(ckpt), limit=1, results=str(results), progress=False)
    benchmark("monodepth2", "clean", checkpoint=str(ckpt), limit=1, results=str(results), progress=False, seed=1)
    files = R.iter_card_files(results)
    assert len(files) == 2
    return results, files


def test_report_warns_about_a_damaged_card_and_renders_the_rest(two_cards, tmp_path, capsys):
    results, files = two_cards
    files[0].write_text(files[0].read_text()[:50])  # truncated by an interrupted copy
    assert main(["report", "--results", str(results), "--out", str(tmp_path / "rep")]) == 0
    err = capsys.readouterr().err
    assert f"skipped unreadable card {files[0]}" in err and "not valid JSON" in err
    assert (tmp_path / "rep" / "index.html").exists()
    assert len((tmp_path / "rep" / "cards.csv").read_text().strip().splitlines()) == 2  # header + the good card


def test_check_with_a_damaged_card_is_an_input_error_not_a_regression(two_cards, tmp_path, capsys):
    results, files = two_cards
    assert main(["check", "--results", str(results), "--save-baseline", str(tmp_path / "b.json")]) == 0
    card = json.loads(files[1].read_text())
    del card["key"]
    files[1].write_text(json.dumps(card))
    capsys.readouterr()
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(results)]) == 2
    err = capsys.readouterr().err
    assert f"cannot read card {files[1]}" in err and "missing field 'key'" in err and "Traceback" not in err


def test_run_measures_a_damaged_card_again_and_replaces_it(two_cards, ckpt):
    results, files = two_cards
    seed0 = next(f for f in files if json.loads(f.read_text())["seed"] == 0)
    good = json.loads(seed0.read_text())
    seed0.write_text("{")
    with pytest.warns(UserWarning, match="damaged card"):
        benchmark("monodepth2", "clean", checkpoint=str(ckpt), limit=1, results=str(results), progress=False)
    again = R.read_card(seed0)
    assert again["key"] == good["key"] and again["metrics"] == good["metrics"]
    assert len(R.iter_card_files(results)) == 2


def test_a_card_of_a_newer_schema_is_refused_naming_both_versions(two_cards, ckpt, capsys):
    results, files = two_cards
    seed0 = next(f for f in files if json.loads(f.read_text())["seed"] == 0)
    card = json.loads(seed0.read_text())
    card["schema_version"] = cards.SCHEMA_VERSION + 1
    seed0.write_text(json.dumps(card))
    newer = f"version {cards.SCHEMA_VERSION + 1} is newer .* reads \\({cards.SCHEMA_VERSION}\\)"
    with pytest.raises(cards.NewerSchemaError, match=newer):
        benchmark("monodepth2", "clean", checkpoint=str(ckpt), limit=1, results=str(results), progress=False)
    assert json.loads(seed0.read_text())["schema_version"] == cards.SCHEMA_VERSION + 1  # not overwritten


# ------------------------------------------------------------------ one listing per run
def test_a_run_lists_the_results_folder_once(two_cards, ckpt, monkeypatch):
    results, _ = two_cards
    calls = []
    real = R.iter_card_files
    monkeypatch.setattr(R, "iter_card_files", lambda d: calls.append(d) or real(d))
    benchmark("monodepth2", "clean", checkpoint=str(ckpt), limit=1, results=str(results), progress=False)
    assert len(calls) == 1


def test_a_card_copied_in_under_another_name_is_found(two_cards, ckpt):
    results, files = two_cards
    moved = results / "elsewhere" / files[0].name
    moved.parent.mkdir()
    os.replace(files[0], moved)
    store = R.ResultsStore(results)
    card = R.read_card(moved)
    assert store.lookup(card)["key"] == card["key"]


# ------------------------------------------------------------------ several writers
WRITER = """
import sys
from robustbench_sfm.training import recipes
recipes.DEMO_STEPS = 2
recipes.Recipe.val_limit = 2
from robustbench_sfm.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_two_processes_on_one_results_folder(tmp_path, rbsfm_env):
    """Two real `rbsfm run` processes, a missing demo checkpoint, one folder:
    the checkpoint is trained once (file lock), every card is whole and unique."""
    results = tmp_path / "shared-results"
    args = ["--suite", "clean", "--limit", "1", "--results", str(results)]
    cmd = [sys.executable, "-c", WRITER, "run", "--model", "monodepth2", *args]
    procs = [subprocess.Popen(cmd + extra, env=rbsfm_env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for extra in ([], ["--seed", "1"])]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outs]
    trained = sum("training it on the synthetic world" in err for _, err in outs)
    assert trained == 1, [err[-1500:] for _, err in outs]
    cards = R.load_cards_list(results)
    assert len(cards) == 2 and len({c["key"] for c in cards}) == 2
    assert len({c["model"]["checkpoint_sha256"] for c in cards}) == 1
    assert not [p for p in results.rglob("*") if p.name.endswith(".tmp")]
