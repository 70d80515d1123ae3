"""Odd files are read right or refused at the door, naming the file: the photos, depth maps and results
folders users really have (16-bit and palette images, mixed sizes, NaN depth, no depth at all, damaged
or swapped cards, a killed writer's leftovers, a plugin whose checkpoint does not load)."""
import json
import os

import numpy as np
import pytest
from conftest import md_table, run_cli
from PIL import Image

from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness import benchmark

H, W = 96, 320


def photos(rng, n=2, size=(H, W)):
    return [rng.integers(0, 256, (*size, 3), dtype=np.uint8) for _ in range(n)]


def folder(root, images, depths=None, save=None, k=False):
    """A folder dataset: images/ (saved by ``save`` or as RGB PNG), depth/ in metres, K.txt if ``k``."""
    (root / "images").mkdir(parents=True)
    for i, img in enumerate(images):
        (save or (lambda a, p: Image.fromarray(a).save(p)))(img, root / "images" / f"{i:03d}.png")
    if depths is not None:
        (root / "depth").mkdir()
        for i, d in enumerate(depths):
            np.save(root / "depth" / f"{i:03d}.npy", d.astype(np.float32))
    if k:
        (root / "K.txt").write_text("200 0 160 0 200 48 0 0 1")
    return root


def depths_for(rng, images):
    return [rng.uniform(3.0, 40.0, img.shape[:2]) for img in images]


def rmse_of(root, tmp_path, name):
    df = benchmark("monodepth2", "clean", f"folder:{root}", checkpoint="demo", results=str(tmp_path / name),
                   progress=False)
    return float(df["rmse"].iloc[0])


@pytest.mark.filterwarnings("ignore:.*grey-scale")
def test_a_16_bit_grey_photo_scores_as_its_8_bit_twin_and_a_palette_one_as_its_rgb(tmp_path):
    rng = np.random.default_rng(0)
    grey = [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(2)]
    rgb = [np.repeat(g[..., None], 3, axis=2) for g in grey]
    depths = depths_for(rng, rgb)
    eight = folder(tmp_path / "eight", rgb, depths)
    sixteen = folder(tmp_path / "sixteen", [g.astype(np.uint16) * 257 for g in grey], depths,
                     save=lambda a, p: Image.fromarray(a).save(p))
    assert Image.open(next((sixteen / "images").iterdir())).mode == "I;16"
    np.testing.assert_array_equal(open_dataset(f"folder:{sixteen}")[0].image_uint8(),
                                  open_dataset(f"folder:{eight}")[0].image_uint8())
    assert rmse_of(sixteen, tmp_path, "r16") == rmse_of(eight, tmp_path, "r8")  # read as near white before
    palette = folder(tmp_path / "palette", rgb, depths, save=lambda a, p: Image.fromarray(a).convert("P").save(p))
    np.testing.assert_array_equal(open_dataset(f"folder:{palette}")[1].image_uint8(),
                                  np.asarray(Image.fromarray(rgb[1]).convert("P").convert("RGB")))


def test_grey_photos_are_said_once_and_a_float_image_is_refused_naming_it(tmp_path):
    rng = np.random.default_rng(1)
    grey = folder(tmp_path / "grey", [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in range(3)])
    ds = open_dataset(f"folder:{grey}")
    with pytest.warns(UserWarning, match="grey-scale images .* read as RGB with three equal channels") as seen:
        for i in range(3):
            ds[i]
    assert sum("grey-scale" in str(w.message) for w in seen) == 1
    floats = folder(tmp_path / "float", [rng.uniform(0, 1, (H, W)).astype(np.float32)],
                    save=lambda a, p: Image.fromarray(a, mode="F").save(p.with_suffix(".png").with_name("000.tif")))
    (floats / "images" / "000.tif").rename(floats / "images" / "000.png")
    with pytest.raises(InputError, match=r"000\.png: a floating-point image"):
        open_dataset(f"folder:{floats}")[0]


@pytest.mark.parametrize("bad, what", [(np.nan, "NaN"), (np.inf, "infinite"), (-2.0, "negative")])
def test_gt_depth_with_nan_inf_or_negative_values_is_refused_naming_the_file(tmp_path, bad, what):
    rng = np.random.default_rng(2)
    images = photos(rng)
    depths = depths_for(rng, images)
    depths[1][10:20, 10:20] = bad  # a block of them: silently dropped before, moving the image's RMSE
    root = folder(tmp_path / "d", images, depths)
    with pytest.raises(InputError, match=rf"depth/001\.npy: 100 {what} value\(s\)"):
        benchmark("monodepth2", "clean", f"folder:{root}", checkpoint="demo", results=str(tmp_path / "r"),
                  progress=False)
    assert not (tmp_path / "r").exists()


def test_images_of_two_sizes_each_take_their_own_k_or_are_refused_with_one_k(tmp_path):
    rng = np.random.default_rng(3)
    images = [*photos(rng, 1), *photos(rng, 1, (120, 360)), *photos(rng, 1)]
    depths = depths_for(rng, images)
    mixed = folder(tmp_path / "mixed", images, depths)
    df = benchmark("monodepth2", "clean", f"folder:{mixed}", checkpoint="demo", results=str(tmp_path / "r"),
                   progress=False)  # a traceback from the contract probe before
    assert int(df["n_images"].iloc[0]) == 3
    ds = open_dataset(f"folder:{mixed}")
    assert float(ds[1].K[0, 0]) == pytest.approx(0.58 * 360) and float(ds[0].K[0, 0]) == pytest.approx(0.58 * W)
    one_k = folder(tmp_path / "one_k", images, depths, k=True)
    with pytest.raises(InputError, match=r"K\.txt: one K in pixels, but images/ holds images of 2 sizes"):
        open_dataset(f"folder:{one_k}")


def test_ground_truth_asked_of_a_folder_without_depth_is_refused_before_anything(tmp_path):
    """(Without --reference such a folder is scored label-free: tests/test_label_free.py.)"""
    rng = np.random.default_rng(4)
    root = folder(tmp_path / "photos", photos(rng))
    r = run_cli(["run", "--model", "monodepth2", "--checkpoint", "demo", "--data", f"folder:{root}",
                 "--reference", "ground-truth", "--suite", "corruptions", "--results", str(tmp_path / "r"),
                 "--quiet"])
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "has no ground-truth depth for its 2 sample(s)" in last and "depth/<image stem>.npy" in last
    assert not (tmp_path / "r").exists()  # 16 cards without a number before
    # cards that hold no depth metric (an older rbsfm wrote such cards): the report renders what they hold
    assert main(["run", "--model", "monodepth2", "--suite", "efficiency", "--results", str(tmp_path / "e"),
                 "--quiet"]) == 0
    assert main(["report", "--results", str(tmp_path / "e"), "--out", str(tmp_path / "rep")]) == 0


@pytest.fixture
def measured(tmp_path):
    df = benchmark("monodepth2", "corruptions", corruptions="fog,gaussian_noise", limit=4,
                   results=str(tmp_path / "r"), progress=False)
    return tmp_path / "r", {p: R.find_card(tmp_path / "r", k) for p, k in zip(df["perturbation"], df["key"],
                                                                             strict=True)}


def test_damaged_cards_count_as_missing_everywhere_and_a_run_measures_them_again(tmp_path, measured):
    results, paths = measured
    before = {p: json.loads(path.read_text()) for p, path in paths.items()}
    paths["clean"].write_bytes(os.urandom(300) + b"\xff\xfe")  # random bytes: a UnicodeDecodeError before
    text = paths["fog"].read_text()
    card = json.loads(text)
    card["metrics"]["rmse"] = float("nan")
    paths["fog"].write_text(json.dumps(card))  # a NaN headline: skipped forever before
    for path in (paths["clean"], paths["fog"]):
        with pytest.raises(R.CardError):
            R.read_card(path)
    assert main(["report", "--results", str(results), "--out", str(tmp_path / "rep")]) == 0
    r = run_cli(["compare", "--results", str(results), "monodepth2", "tt_deit"])
    assert "Traceback" not in r.stderr
    r = run_cli(["check", "--results", str(results), "--save-baseline", str(tmp_path / "b.json")])
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "cannot read card" in r.stderr
    benchmark("monodepth2", "corruptions", corruptions="fog,gaussian_noise", limit=4, results=str(results),
              progress=False)
    for p, path in paths.items():
        assert json.loads(path.read_text())["metrics"] == before[p]["metrics"], p


def test_a_card_copied_over_another_is_damaged_and_measured_again(tmp_path, measured):
    results, paths = measured
    fog = json.loads(paths["fog"].read_text())
    paths["fog"].write_text(paths["gaussian_noise"].read_text())  # the fog card overwritten by the gaussian one
    with pytest.raises(R.CardError, match="under the name of card"):
        R.read_card(paths["fog"])
    errors = []
    cards = R.load_cards_list(results, errors)
    assert sorted(c["perturbation"]["name"] for c in cards) == ["clean", "gaussian_noise"] and len(errors) == 1
    benchmark("monodepth2", "corruptions", corruptions="fog,gaussian_noise", limit=4, results=str(results),
              progress=False)
    assert json.loads(paths["fog"].read_text())["metrics"] == fog["metrics"]


def test_a_killed_writers_temporary_files_go_on_the_next_run_a_live_writers_stay(tmp_path, measured):
    from robustbench_sfm import files

    results, paths = measured
    host = files._OWNER.rsplit("-", 1)[0]
    dead = paths["fog"].with_name(f".{paths['fog'].name}.{host}-999999.a1b2c3.tmp")
    live = paths["fog"].with_name(f".{paths['fog'].name}.{files._OWNER}.d4e5f6.tmp")
    dead.write_text("{half a card")
    live.write_text("{a card being written")
    benchmark("monodepth2", "corruptions", corruptions="fog,gaussian_noise", limit=4, results=str(results),
              progress=False)
    assert not dead.exists() and live.exists()


def test_a_plugin_whose_checkpoint_does_not_load_is_one_line_and_exit_2(tmp_path):
    plugin = tmp_path / "myplugin.py"
    plugin.write_text("import torch\n\ndef make(checkpoint=None):\n"
                      "    torch.load(checkpoint, weights_only=True)\n    raise AssertionError('unreachable')\n")
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint at all")
    r = run_cli(["run", "--model", f"{plugin}:make", "--checkpoint", str(broken), "--suite", "clean",
                 "--results", str(tmp_path / "r"), "--quiet"], cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"cannot load checkpoint {broken}" in lines[0], r.stderr


# ------------------------------------------------------------------ every comparison paired (issue 44.1)
def test_a_drop_beside_a_clean_card_of_another_run_is_paired_on_the_images_both_scored(tmp_path):
    """Corruption cards on 2 images beside a clean card on 4 (another suite's run): the report's drop is the
    paired one on the 2 shared images (as compare computes it), and it says on how many it rests."""
    from robustbench_sfm.reporting.evidence import Evidence, shared_images

    results = str(tmp_path / "r")
    benchmark("monodepth2", "corruptions", corruptions="gaussian_noise,fog", limit=2, results=results,
              progress=False)
    benchmark("monodepth2", "clean", limit=4, results=results, progress=False)
    cards = R.load_cards_list(results)
    clean4 = next(c for c in cards if c["perturbation"]["name"] == "clean" and c["n_images"] == 4)
    clean2 = next(c for c in cards if c["perturbation"]["name"] == "clean" and c["n_images"] == 2)
    gauss = next(c for c in cards if c["perturbation"]["name"] == "gaussian_noise")
    assert shared_images(gauss, clean4) == 2 and shared_images(clean2, clean4) == 2
    ev = Evidence(cards, 2000)
    on_shared = ev.difference(gauss["key"], clean4["key"], "rmse")
    same_images = ev.difference(gauss["key"], clean2["key"], "rmse")
    assert on_shared.estimate == pytest.approx(same_images.estimate, rel=1e-12) and on_shared.of == (2, 4)
    unpaired = gauss["metrics"]["rmse"] - clean4["metrics"]["rmse"]
    assert abs(unpaired - on_shared.estimate) > 1e-3  # what the drop table showed before
    out = tmp_path / "rep"
    assert main(["report", "--results", results, "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    drop = md_table(md, "drop")
    row = next(line for line in drop.splitlines() if line.startswith("| monodepth2"))
    header = next(line for line in drop.splitlines() if line.startswith("| model"))
    gauss_col = [c.strip() for c in header.strip("|").split("|")].index("gaussian\\_noise")
    cell = [c.strip() for c in row.strip("|").split("|")][gauss_col]
    assert cell.startswith(f"{on_shared.estimate:.3f}") and "∩2" in cell, cell
    assert "∩N after an interval: a comparison on the N images both its cards scored" in md


# ------------------------------------------------------------------ one rule picks a card (issue 44.2)
def _as_older_version(card: dict) -> dict:
    """The card as the previous version of its suite would have written it (an older rbsfm's run)."""
    from robustbench_sfm import cards as C

    old = json.loads(json.dumps(card))
    old["suite"]["version"] = str(int(old["suite"]["version"]) - 1)
    old["protocol"]["version"] = old["protocol"]["version"].replace(f"suite:{card['suite']['version']}",
                                                                    f"suite:{old['suite']['version']}")
    for m in old["metrics"]:  # other numbers, as another version measures another thing
        old["metrics"][m] = None if old["metrics"][m] is None else old["metrics"][m] * 1.05
    old.pop("per_image", None)
    old["key"] = C.job_key(**C.identity(old))
    return old


def test_the_current_suite_version_answers_and_an_older_one_only_where_none_is_current_marked_stale(tmp_path):
    from robustbench_sfm.reporting.compare import compare_models

    results = tmp_path / "r"
    benchmark("monodepth2", "pgd", eps="4", limit=2, results=str(results), progress=False)
    benchmark("tt_deit", "pgd", eps="4", limit=2, results=str(results), progress=False)
    cards = R.load_cards_list(results)
    current = {c["model"]["name"]: c for c in cards if c["perturbation"]["name"] == "pgd"}
    older = _as_older_version(current["monodepth2"])
    R.write_card(older, results)  # file-name order put the older one first before
    out = tmp_path / "rep"
    assert main(["report", "--results", str(results), "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    pgd = md_table(md, "pgd")
    row = next(line for line in pgd.splitlines() if line.startswith("| monodepth2"))
    assert f"{current['monodepth2']['metrics']['rmse']:.3f}" in row and "°" not in row
    rows = compare_models(str(results), "monodepth2", "tt_deit", resamples=200)["rows"]
    at4 = [r for r in rows if r["perturbation"] == "pgd"]
    assert len(at4) == 1 and at4[0]["a"] == current["monodepth2"]["metrics"]["rmse"]
    # only the older card: it answers, marked stale in the report, the page and compare
    R.find_card(results, current["monodepth2"]["key"]).unlink()
    assert main(["report", "--results", str(results), "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    pgd = md_table(md, "pgd")
    row = next(line for line in pgd.splitlines() if line.startswith("| monodepth2"))
    assert f"{older['metrics']['rmse']:.3f}°" in row
    assert "° after a number: its card is from an older version of its suite" in md
    assert "<b>°</b> after a number: its card is from an older version" in (out / "index.html").read_text()


# ------------------------------------------------------------------ nothing lost on Ctrl-C or kill (issue 44.6)
def test_a_pass_killed_mid_way_resumes_from_its_last_chunk_and_writes_the_same_cards(tmp_path, rbsfm_env):
    """The pipelined pass journals after every chunk: SIGKILL it once its journal holds a few chunks, run it
    again, and it goes on from there (it started from zero before: its cards were written at the end) and
    writes cards with the same numbers, image by image, as an uninterrupted run."""
    import signal
    import subprocess
    import sys
    import time

    import torch

    args = ["run", "--model", "monodepth2", "--suite", "corruptions", "--corruptions", "fog,glass_blur,snow",
            "--limit", "16", "--batch-size", "2", "--quiet"]
    ref = tmp_path / "ref"
    assert run_cli([*args, "--results", str(ref)], env=rbsfm_env).returncode == 0
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "robustbench_sfm", *args, "--results", str(out)], env=rbsfm_env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    journal, deadline, chunks = out / ".journal", time.monotonic() + 300, 0
    while time.monotonic() < deadline and proc.poll() is None:
        files = list(journal.glob("*.pt")) if journal.is_dir() else []
        if files:
            try:
                chunks = int(torch.load(files[0], weights_only=True)["chunks"])
            except Exception:  # noqa: BLE001 - caught mid-rename: look again
                chunks = 0
            if chunks >= 3:
                break
        time.sleep(0.05)
    assert proc.poll() is None and chunks >= 3, "the run ended before it could be killed mid-way"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert not list(R.iter_card_files(out))  # the pass writes its cards at its end: none yet
    again = run_cli([*[a for a in args if a != "--quiet"], "--results", str(out)], env=rbsfm_env)
    assert again.returncode == 0, again.stderr
    assert f"after {chunks}" in again.stderr or "rbsfm: resuming 4 cards after" in again.stderr, again.stderr
    assert not list(journal.glob("*.pt"))  # its cards written: the journal is gone
    mine = {c["key"]: c for c in R.load_cards_list(out)}
    theirs = {c["key"]: c for c in R.load_cards_list(ref)}
    assert set(mine) == set(theirs) and len(mine) == 4
    for key, c in mine.items():
        assert c["metrics"] == theirs[key]["metrics"], c["perturbation"]["name"]
        assert c["per_image"] == theirs[key]["per_image"]
        assert c["n_images"] == 16
