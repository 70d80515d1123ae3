"""`rbsfm report` renders from cards alone; `rbsfm check` fails on regressions."""
import json

import pandas as pd
import pytest

from corruptions import NAMES
from robustbench_sfm import results as R
from robustbench_sfm.check import run_check
from robustbench_sfm.cli import main
from robustbench_sfm.errors import InputError
from robustbench_sfm.report import render_report, tables


def write(results, model, name, level, rmse, kind="corruption"):
    card = R.make_card(model={"name": model, "checkpoint_sha256": "abcdef0123"},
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
    assert list(board.index) == ["good (abcdef01)", "bad (abcdef01)"] and board["rank"].tolist() == [1, 2]


def test_report_writes_files(cards, tmp_path):
    out = tmp_path / "rep"
    files = render_report(str(cards), str(out))
    names = {f.name for f in files}
    assert {"leaderboard.md", "index.html", "cards.csv", "baseline.csv"} <= names
    assert any(n.startswith("heatmap_corruptions") for n in names)
    md = (out / "leaderboard.md").read_text()
    assert "mean-15" in md and "good (abcdef01)" in md
    with pytest.raises(InputError, match="no result cards"):
        render_report(str(tmp_path / "none"), str(out))


def test_check_passes_on_its_own_baseline_and_fails_on_regression(cards, tmp_path):
    out = tmp_path / "rep"
    render_report(str(cards), str(out))
    ok, findings = run_check(str(out / "baseline.csv"), str(cards), 0.05)
    assert ok and findings and all(f.status == "ok" for f in findings)
    base = pd.read_csv(out / "baseline.csv")
    base.loc[base.perturbation == "fog", "rmse"] *= 0.5  # the new results are now twice as bad
    base.to_csv(out / "tighter.csv", index=False)
    ok, findings = run_check(str(out / "tighter.csv"), str(cards), 0.05)
    assert not ok and sum(f.status == "regression" for f in findings) == 2
    assert main(["check", "--baseline", str(out / "tighter.csv"), "--results", str(cards)]) == 1
    assert main(["check", "--baseline", str(out / "baseline.csv"), "--results", str(cards)]) == 0


def test_check_flags_missing_results_and_bad_baselines(cards, tmp_path):
    rows = [{"model": "ghost", "dataset": "synthetic@v1", "split": "test", "perturbation": "clean", "level": None,
             "rmse": 1.0}]
    (tmp_path / "b.json").write_text(json.dumps(rows))
    ok, findings = run_check(str(tmp_path / "b.json"), str(cards))
    assert not ok and findings[0].status == "missing"
    (tmp_path / "c.csv").write_text("model,rmse\nx,1\n")
    assert main(["check", "--baseline", str(tmp_path / "c.csv"), "--results", str(cards)]) == 2
