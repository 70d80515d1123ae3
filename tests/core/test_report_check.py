"""`rbsfm report` renders from cards alone; `rbsfm check` fails on regressions."""
import json

import pytest

from corruptions import NAMES
from robustbench_sfm import cards as C
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.errors import InputError
from robustbench_sfm.reporting.gate import run_check
from robustbench_sfm.reporting.report import render_report
from robustbench_sfm.reporting.tables import tables


def write(results, model, name, level, rmse, kind="corruption"):
    card = C.make_card(model={"name": model, "weights_sha256": "abcdef0123"},
                       dataset={"name": "synthetic@v1", "split": "test"},
                       perturbation={"kind": kind, "name": name, "level": level},
                       protocol={"name": "kitti_eigen", "version": "1"}, seed=0,
                       metrics={"rmse": rmse, "abs_rel": rmse / 40, "a1": 1 - rmse / 20}, n_images=10,
                       suite={"name": "all", "version": "1"})
    R.write_card(card, results)


@pytest.fixture
def cards(tmp_path):
    res = tmp_path / "results"
    for model, base in (("good", 4.0), ("bad", 5.0)):
        write(res, model, "clean", None, base, "clean")
        for i, n in enumerate(NAMES):
            write(res, model, n, 5.0, base + 1 + 0.1 * i)
        for eps in (0.25, 1.0, 4.0, 16.0):
            write(res, model, "pgd", eps, base + eps / 4, "attack")
        for d in ("flip_h", "flip_v"):
            for eps in (1.0, 2.0, 4.0):
                write(res, model, d, eps, base + eps, "attack")
    return res


def test_tables_from_cards(cards):
    t = tables(R.load_cards(cards))
    c = t["corruptions"]
    assert list(c.columns) == ["clean", *NAMES, "mean-15"]
    row = c.loc["good (abcdef01)"]
    assert row["clean"] == 4.0 and row["mean-15"] == pytest.approx(5.0 + 0.7)
    assert t["pgd"].loc["good (abcdef01)", 0.0] == 4.0 and t["pgd"].loc["good (abcdef01)", 16.0] == 8.0
    assert t["flip"].loc["bad (abcdef01)", ("flip_h", "mean")] == pytest.approx(5.0 + 7 / 3)
    board = t["leaderboard"]
    assert list(board.index) == ["good (abcdef01)", "bad (abcdef01)"] and board["rank"].tolist() == ["1", "2"]


def test_report_writes_files(cards, tmp_path):
    out = tmp_path / "rep"
    files = render_report(str(cards), str(out))
    names = {f.name for f in files}
    assert {"leaderboard.md", "index.html", "cards.csv"} <= names
    assert any(n.startswith("heatmap_corruptions") for n in names)
    md = (out / "leaderboard.md").read_text()
    assert "mean-15" in md and "good (abcdef01)" in md
    with pytest.raises(InputError, match="no result cards"):
        render_report(str(tmp_path / "none"), str(out))


# ------------------------------------------------------------------ rbsfm check: the CI gate
def save(cards, path, *extra):
    assert main(["check", "--results", str(cards), "--save-baseline", str(path), *extra]) == 0
    return json.loads(path.read_text())


def edit_card(results, model, perturbation, level, **metrics):
    for p in R.iter_card_files(results):
        card = R.read_card(p)
        if (card["model"]["name"], card["perturbation"]["name"], card["perturbation"]["level"]) == \
                (model, perturbation, level):
            card["metrics"].update(metrics)
            R.write_card(card, results)
            return card
    raise AssertionError("no such card")


def test_baseline_is_versioned_data_with_one_entry_per_card(cards, tmp_path):
    b = save(cards, tmp_path / "b.json")
    assert b["format"] == "rbsfm-baseline" and b["schema_version"] == 2
    assert len(b["entries"]) == len(R.iter_card_files(cards)) == 2 * (1 + 15 + 4 + 6)
    e = next(e for e in b["entries"] if e["model"] == "good" and e["perturbation"] == "fog")
    assert e["weights_sha256"] == "abcdef0123" and e["protocol_version"] == "1" and e["n_images"] == 10
    assert e["metrics"]["rmse"] == pytest.approx(4.0 + 1 + 0.1 * NAMES.index("fog"))
    aggs = {(a["model"], a["aggregate"]): a["value"] for a in b["aggregates"]}
    assert aggs[("good", "mu_rmse_natural")] == pytest.approx(5.7)  # 4 + 1 + 0.1 * mean(0..14)
    assert aggs[("bad", "mu_rmse_flip_h")] == pytest.approx(5.0 + 7 / 3)


def test_check_passes_on_its_own_baseline(cards, tmp_path, capsys):
    save(cards, tmp_path / "b.json")
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards), "--tolerance", "0"]) == 0
    assert "0 regression" not in capsys.readouterr().out


def test_a_regression_beyond_its_tolerance_fails_with_its_row(cards, tmp_path, capsys):
    save(cards, tmp_path / "b.json")
    edit_card(cards, "good", "fog", 5.0, rmse=(4.0 + 1 + 0.1 * NAMES.index("fog")) * 1.03)  # +3% > 2% default
    capsys.readouterr()
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards)]) == 1
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("regression") and "fog" in line)
    assert "good synthetic@v1/test fog@5" in row and "rmse" in row and "+3.0%" in row
    # the µRMSE aggregate moved by 0.2%: within its 2%
    code, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert [f.metric for f in findings if f.status == "regression"] == ["rmse"]
    # a looser tolerance for rmse alone lets it pass; the same 3% under 0.05 is fine
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards),
                 "--tolerance", "rmse=0.05"]) == 0


def test_accuracies_regress_when_they_fall_by_an_absolute_margin(cards, tmp_path):
    b = save(cards, tmp_path / "b.json")
    a1 = next(e for e in b["entries"] if e["model"] == "bad" and e["perturbation"] == "clean")["metrics"]["a1"]
    edit_card(cards, "bad", "clean", None, a1=a1 + 0.01)  # better: an improvement, not a failure
    code, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert code == 0 and [f.status for f in findings if f.metric == "a1" and f.status != "ok"] == ["improvement"]
    edit_card(cards, "bad", "clean", None, a1=a1 - 0.004)  # worse, within 0.005
    assert run_check(str(tmp_path / "b.json"), str(cards))[0] == 0
    edit_card(cards, "bad", "clean", None, a1=a1 - 0.006)
    code, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert code == 1 and [(f.metric, f.status) for f in findings if f.failing] == [("a1", "regression")]


def test_tolerances_in_the_baseline_file_and_zero_is_exact(cards, tmp_path):
    save(cards, tmp_path / "b.json", "--tolerance", "rmse=0")
    edit_card(cards, "good", "clean", None, rmse=4.0 + 1e-9)
    assert run_check(str(tmp_path / "b.json"), str(cards))[0] == 1
    assert run_check(str(tmp_path / "b.json"), str(cards), tolerance="rmse=0.001")[0] == 0  # command line wins


def test_missing_new_and_stale_cards(cards, tmp_path, capsys):
    save(cards, tmp_path / "b.json")
    fog = next(p for p in R.iter_card_files(cards) if "fog" in p.name and "good" in str(p))
    fog.unlink()
    code, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert code == 1 and {(f.status, f.what) for f in findings if f.failing} >= {
        ("missing", "good synthetic@v1/test fog@5")}
    assert any(f.status == "missing" and f.metric == "mu_rmse_natural" for f in findings)  # incomplete, not averaged
    write(cards, "newcomer", "clean", None, 3.0, "clean")
    write(cards, "good", "fog", 5.0, 6.0)
    findings = run_check(str(tmp_path / "b.json"), str(cards))[1]
    assert any(f.status == "new" and f.what.startswith("newcomer") for f in findings)
    # a protocol / suite version change: stale, never compared
    b = json.loads((tmp_path / "b.json").read_text())
    for e in b["entries"]:
        e["protocol_version"] = "0"
    (tmp_path / "old.json").write_text(json.dumps(b))
    code, findings = run_check(str(tmp_path / "old.json"), str(cards))
    assert code == 3 and findings and {f.status for f in findings} <= {"stale", "ok", "missing", "new", "improvement"}
    assert all(f.status != "regression" for f in findings)
    capsys.readouterr()
    assert main(["check", "--baseline", str(tmp_path / "old.json"), "--results", str(cards)]) == 3
    assert "stale" in capsys.readouterr().out


def test_update_rewrites_the_baseline_after_a_deliberate_change(cards, tmp_path):
    save(cards, tmp_path / "b.json", "--tolerance", "rmse=0.01")
    edit_card(cards, "good", "clean", None, rmse=9.0)
    assert run_check(str(tmp_path / "b.json"), str(cards))[0] == 1
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards), "--update"]) == 0
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["tolerances"] == {"rmse": 0.01}
    assert run_check(str(tmp_path / "b.json"), str(cards))[0] == 0


def test_a_retrained_checkpoint_is_reported_and_comparable_by_model(cards, tmp_path):
    save(cards, tmp_path / "b.json")
    for p in R.iter_card_files(cards):
        card = R.read_card(p)
        if card["model"]["name"] == "good":
            p.unlink()
            card["model"]["weights_sha256"] = "feedbeef00"
            card["key"] = card["key"][::-1]
            R.write_card(card, cards)
    code, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert code == 1 and any(f.status == "checkpoint_changed" for f in findings)
    assert run_check(str(tmp_path / "b.json"), str(cards), match="model")[0] == 0


def test_verdict_formats(cards, tmp_path, capsys):
    save(cards, tmp_path / "b.json")
    edit_card(cards, "bad", "pgd", 16.0, rmse=50.0)
    capsys.readouterr()
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards), "--format", "json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["exit_code"] == 1 and data["counts"]["regression"] == 1
    assert data["findings"][0]["what"] == "bad synthetic@v1/test pgd@16" and data["findings"][0]["current"] == 50.0
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards), "--format", "md"]) == 1
    md = capsys.readouterr().out
    assert md.startswith("| status | card |") and "| regression | bad synthetic@v1/test pgd@16 | rmse |" in md


def test_bad_input_names_the_file_and_entry(cards, tmp_path, capsys):
    b = save(cards, tmp_path / "b.json")
    cases = {
        "other_schema.json": {**b, "schema_version": 99},
        "not_baseline.json": [{"model": "x"}],
        "unknown_metric.json": {**b, "entries": [{**b["entries"][0], "metrics": {"rmsee": 1.0}}]},
    }
    for name, data in cases.items():
        (tmp_path / name).write_text(json.dumps(data))
        assert main(["check", "--baseline", str(tmp_path / name), "--results", str(cards)]) == 2, name
        err = capsys.readouterr().err
        assert str(tmp_path / name) in err, (name, err)
    assert "rmsee" in (main(["check", "--baseline", str(tmp_path / "unknown_metric.json"), "--results", str(cards)])
                       and capsys.readouterr().err)
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(cards),
                 "--tolerance", "rmsr=0.1"]) == 2
    assert "Did you mean 'rmse'" in capsys.readouterr().err
    assert main(["check", "--baseline", str(tmp_path / "b.json"), "--results", str(tmp_path / "nowhere")]) == 2
    assert "results folder" in capsys.readouterr().err
    ghost = {**b, "entries": [{**b["entries"][0], "key": "0" * 24, "model": "ghost"}], "aggregates": []}
    (tmp_path / "ghost.json").write_text(json.dumps(ghost))
    assert main(["check", "--baseline", str(tmp_path / "ghost.json"), "--results", str(cards)]) == 2
    assert "match a card" in capsys.readouterr().err


def test_a_heatmap_explains_its_marks_and_is_cropped_to_what_it_draws(tmp_path):
    """The ▲ / ▼ legend is in the figure itself, and the file ends just below the
    rotated tick labels: neither cut off nor followed by a blank strip."""
    import matplotlib.image as mpimg
    import numpy as np
    import pandas as pd

    from robustbench_sfm.reporting import figures

    t = pd.DataFrame([[7.6, 10.1, 8.2], [7.7, 8.8, 11.4]], index=["monodepth2 (7605d02e)", "tt_deit (bb738fbd)"],
                     columns=["clean", "gaussian_noise", "jpeg_compression"])
    png, svg = figures.heatmap(t, "RMSE, corruptions", tmp_path / "h", marks={("tt_deit (bb738fbd)", "clean"): "▲"},
                               legend="▲ / ▼: worse / better than monodepth2")
    assert "worse / better than monodepth2" in svg.read_text()
    img = mpimg.imread(png)[..., :3]
    ink = np.where((img < 0.9).any(axis=(1, 2)))[0]  # rows with anything drawn
    pad = figures.PAD_INCHES * figures.DPI
    assert ink[0] > 0 and ink[-1] < img.shape[0] - 1, "something is cut off at the top or bottom edge"
    assert img.shape[0] - 1 - ink[-1] <= pad + 3, f"a blank strip of {img.shape[0] - 1 - ink[-1]} px at the bottom"
    assert ink[0] <= pad + 3


def test_a_report_removes_what_its_previous_render_wrote_and_this_one_does_not(tmp_path):
    """A model dropped from the results leaves no table or figure of it behind; files the report never
    wrote (the user's notes, the cards) stay."""
    from robustbench_sfm.reporting.report import MANIFEST

    res = tmp_path / "r"
    for m in ("a", "b"):
        write(res, m, "clean", None, 4.0, "clean")
    out = tmp_path / "rep"
    render_report(str(res), str(out), resamples=200)
    first = set(json.loads((out / MANIFEST).read_text())["files"])
    (out / "notes.txt").write_text("mine")
    (out / "old_figure.png").write_bytes(b"x")  # not the report's: never touched
    stale = out / "only_in_the_first.csv"
    stale.write_text("x")
    (out / MANIFEST).write_text(json.dumps({"files": sorted(first | {stale.name})}))
    render_report(str(res), str(out), resamples=200)
    assert not stale.exists()
    assert (out / "notes.txt").read_text() == "mine" and (out / "old_figure.png").exists()
    assert set(json.loads((out / MANIFEST).read_text())["files"]) == first


def test_a_report_says_which_previews_it_could_not_draw(tmp_path, capsys):
    """A card whose preview is gone (a git checkout of committed cards: previews are not committed) loses its
    panel; the report says so, naming the file, instead of dropping the figure silently."""
    res = tmp_path / "r"
    write(res, "a", "clean", None, 4.0, "clean")
    (path,) = res.rglob("*.json")
    card = json.loads(path.read_text())
    card["preview"] = path.name[: -len(".json")] + ".preview.npz"
    path.write_text(json.dumps(card))
    render_report(str(res), str(tmp_path / "rep"), resamples=200)
    err = capsys.readouterr().err
    assert "1 card(s)" in err and card["preview"] in err and "missing or unreadable" in err
    (path.with_name(card["preview"])).write_bytes(b"not an npz")
    render_report(str(res), str(tmp_path / "rep"), resamples=200)
    assert card["preview"] in capsys.readouterr().err
