"""Shipped demo weights: the checkpoints the README's main job, the CI gate
and the demo leaderboard use come with the package, pinned by sha256, so a
fresh install measures fixed weights and never trains them first."""
import shutil
import subprocess
import sys
import zipfile

import pytest
from conftest import ROOT

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.errors import InputError
from robustbench_sfm.files import file_sha256
from robustbench_sfm.training import demo_zoo, recipes

GATE_MODELS = ("monodepth2", "tt_deit")  # .ci/gate and the README's main job (tt_deit)
LEADERBOARD_MODELS = ("monodepth2", "tc", "ct", "tt_deit", "tt_pvt")  # reports/make_demo.sh
KNOWN_ANSWER_MODELS = ("monodepth2_noise_aug", "monodepth2_blur_aug", "monodepth2_adv4")  # trained: shipped too


def test_the_gate_and_leaderboard_models_are_shipped_and_current():
    assert set(LEADERBOARD_MODELS) | set(GATE_MODELS) | set(KNOWN_ANSWER_MODELS) <= set(demo_zoo.SHIPPED)
    for name, entry in demo_zoo.SHIPPED.items():
        assert entry.demo_key == demo_zoo.demo_key(name), (
            f"the shipped demo weights of {name} were trained under another recipe / data version: "
            f"re-ship them with `python tools/ship_demo_weights.py {name}` and `.ci/gate --update`")
        path = entry.path(name)
        assert file_sha256(path) == entry.sha256
        model = rb.create_model(name, checkpoint=str(path))  # loads strictly into the demo architecture
        assert model.checkpoint_sha256 == entry.sha256
    total = sum(e.path(n).stat().st_size for n, e in demo_zoo.SHIPPED.items())
    assert total <= 100 * 2**20  # eight demo checkpoints of ~12 MB (demo_zoo.py says why each is there)


def test_make_demo_and_the_gate_use_shipped_models_only():
    gate = (ROOT / ".ci" / "gate").read_text()
    demo = (ROOT / "reports" / "make_demo.sh").read_text()
    assert all(m in gate for m in GATE_MODELS)
    assert all(m in demo for m in LEADERBOARD_MODELS + KNOWN_ANSWER_MODELS)


def test_a_fresh_cache_runs_a_shipped_model_without_training(tmp_path, monkeypatch):
    def no_training(*a, **k):
        raise AssertionError("a shipped model was trained")

    monkeypatch.setattr("robustbench_sfm.training.trainer.train", no_training)
    monkeypatch.setenv("RBSFM_CACHE", str(tmp_path / "empty-cache"))
    assert demo_zoo.demo_available("tt_deit") and not demo_zoo.demo_path("tt_deit").exists()
    rb.benchmark("tt_deit", "clean", limit=1, results=str(tmp_path / "r"), progress=False)
    (card,) = R.load_cards_list(tmp_path / "r")
    assert card["model"]["weights"] == "demo"
    assert card["model"]["checkpoint_sha256"] == demo_zoo.SHIPPED["tt_deit"].sha256
    assert not (tmp_path / "empty-cache" / "zoo").exists() or not list((tmp_path / "empty-cache" / "zoo").iterdir())


def test_a_damaged_shipped_file_is_refused_by_name(tmp_path, monkeypatch):
    folder = tmp_path / "weights"
    folder.mkdir()
    shutil.copy(demo_zoo.SHIPPED["monodepth2"].path("monodepth2"), folder / "monodepth2.safetensors")
    data = bytearray((folder / "monodepth2.safetensors").read_bytes())
    data[-10] ^= 0xFF
    (folder / "monodepth2.safetensors").write_bytes(bytes(data))
    monkeypatch.setattr(demo_zoo, "SHIPPED_DIR", folder)
    monkeypatch.setattr(demo_zoo, "_verified", set())
    with pytest.raises(InputError, match="damaged.*monodepth2.safetensors|monodepth2.safetensors.*damaged"):
        demo_zoo.demo_checkpoint("monodepth2")
    (folder / "monodepth2.safetensors").unlink()
    with pytest.raises(InputError, match="missing"):
        demo_zoo.demo_checkpoint("monodepth2")


def test_a_stale_shipped_entry_falls_back_to_the_cache(monkeypatch):
    monkeypatch.setattr(recipes, "DEMO_STEPS", 3)  # another recipe: another demo key
    assert demo_zoo.shipped_weights("monodepth2") is None
    assert not demo_zoo.demo_available("monodepth2")
    assert demo_zoo.shipped_weights("monodepth2", seed=1) is None


def test_a_checkpoint_file_is_the_same_bytes_every_time_it_is_saved(tmp_path):
    """safetensors writes its metadata in a random order per save; saved
    through save_rbsfm, the same weights always hash the same (the card key
    depends on it). 16 saves: all alike by chance only with p = 2^-15."""
    model = rb.create_model("monodepth2")
    shas = {file_sha256(model.save(tmp_path / f"m{i}.safetensors")) for i in range(16)}
    assert len(shas) == 1
    for name, entry in demo_zoo.SHIPPED.items():  # the shipped files are in that canonical form
        from robustbench_sfm.models.checkpoints import canonical_safetensors

        data = entry.path(name).read_bytes()
        assert canonical_safetensors(data) == data, name


def test_the_wheel_carries_the_shipped_weights(tmp_path):
    """A fresh `pip install` (not editable) must get the files: built as pip builds it."""
    had_build = (ROOT / "build").exists()
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
                          "-w", str(tmp_path), "-q"], capture_output=True, text=True, timeout=600)
    if not had_build:  # setuptools builds in the source tree
        shutil.rmtree(ROOT / "build", ignore_errors=True)
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("robustbench_sfm-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for name in demo_zoo.SHIPPED:
        assert f"robustbench_sfm/training/demo_weights/{name}.safetensors" in names
    for data in ("reporting/published.json", "reporting/templates/leaderboard.html.j2",
                 "reporting/templates/leaderboard.css", "reporting/templates/leaderboard.js"):
        assert f"robustbench_sfm/{data}" in names  # the report cannot render without them


@pytest.mark.slow
def test_retraining_a_shipped_model_reproduces_it(tmp_path):
    """monodepth2 (the cheapest shipped model, ~4 minutes here): the same
    quality anywhere (abs rel within 0.02 of the shipped weights' on the
    synthetic test split), and on a machine like the one that trained the
    shipped file (same torch, same instruction set) the same bytes."""
    import torch

    from robustbench_sfm.training import train

    shipped = demo_zoo.SHIPPED["monodepth2"].path("monodepth2")
    out = tmp_path / "retrained.safetensors"
    train("monodepth2", preset="demo", out=str(out), seed=0, progress=False)
    scores = {}
    for label, ckpt in (("shipped", shipped), ("retrained", out)):
        df = rb.benchmark("monodepth2", "clean", checkpoint=str(ckpt), results=str(tmp_path / label),
                          progress=False)
        scores[label] = float(df.iloc[0]["abs_rel"])
    assert abs(scores["retrained"] - scores["shipped"]) < 0.02, scores
    from robustbench_sfm.models.checkpoints import read_rbsfm

    ours, theirs = read_rbsfm(out)[0], read_rbsfm(shipped)[0]
    same = ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
    if demo_zoo.trained_here():
        assert same and file_sha256(out) == demo_zoo.SHIPPED["monodepth2"].sha256
    else:
        print(f"not the producing machine ({demo_zoo.machine_fingerprint()}): weights "
              f"{'identical' if same else 'differ'}; sha256 {file_sha256(out)[:12]} vs "
              f"{demo_zoo.SHIPPED['monodepth2'].sha256[:12]}")
    assert torch.isfinite(torch.tensor(list(scores.values()))).all()
