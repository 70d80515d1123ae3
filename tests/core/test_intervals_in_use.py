"""Intervals where a user reads them: the report (Markdown, CSV), rank bands,
`rbsfm check --rule noise`, and cards of schema 1 (no per-image values) that
still render and gate, with their numbers marked "no interval"."""
import csv
import json

import numpy as np
import pytest
from conftest import md_table, rmse_card

from corruptions import NAMES
from robustbench_sfm import cards as C
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.metrics.depth import METRIC_NAMES
from robustbench_sfm.reporting.report import render_report

N = 40
IDS = [f"2011_09_26_drive_0002_sync {i:010d} l" for i in range(N)]
DIFFICULTY = np.random.default_rng(0).gamma(3.0, 2.0, N)  # what makes an image hard, for every model


def card(model, name, level, offset, spread=0.05, images=None, seed=0):
    """A card whose per-image RMSE is the image's difficulty plus the model's
    offset and a little noise of its own (so models pair on images)."""
    noise = np.random.default_rng([seed, sum(map(ord, model)), NAMES.index(name) if name in NAMES else 99])
    rmse = DIFFICULTY + offset + (level or 0) * 0.1 + noise.normal(0.0, spread, N)
    return rmse_card(model, name, level, rmse, IDS, "abcdef0123" + model, images)


def write_models(results, models, **kw):
    for model, offset in models.items():
        R.write_card(card(model, "clean", None, offset, **kw), results)
        for n in NAMES:
            R.write_card(card(model, n, 3.0, offset + 1.0, **kw), results)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("iv") / "results"
    write_models(root, {"good": 0.0, "twin": 0.0, "bad": 1.5})
    return root


def to_schema_1(results, out):
    """The same cards as an older rbsfm wrote them: no per-image values, schema 1."""
    for p in R.iter_card_files(results):
        c = json.loads(p.read_text())
        c.pop("per_image", None)
        c["dataset"].pop("images", None)
        c["schema_version"] = 1
        c["key"] = C.job_key(**{k: v for k, v in C.identity(c).items() if k != "images"})
        target = R.card_path(out, c)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(c))
    return out


def test_the_report_shows_intervals_and_rank_bands(results, tmp_path):
    render_report(str(results), str(tmp_path / "rep"))
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    board = md_table(md, "leaderboard")
    rows = {line.split("|")[1].strip().split(" ")[0]: line.split("|")[2:-1] for line in board.splitlines()
            if line.startswith("| ") and "(abcdef01)" in line}
    # good and twin differ by noise only: they share a band; bad is clearly third
    assert [rows[m][0].strip() for m in ("good", "twin", "bad")] == ["1–2", "1–2", "3"]
    assert all("[" in cell for cell in rows["good"][1:-1])  # every number with its interval
    page = (tmp_path / "rep" / "index.html").read_text()
    assert page.count('band 1–2 over the paired bootstrap">1–2</td>') == 2 and '<span class="ci">[' in page
    table = list(csv.DictReader(next((tmp_path / "rep").glob("leaderboard_*.csv")).open()))
    row = next(r for r in table if any(str(v).startswith("bad") for v in r.values()))
    lo_cols = [k for k in row if k.endswith("_lo")]
    assert lo_cols, "CSV has lo / hi columns"
    col = lo_cols[0][:-3]
    assert float(row[col + "_lo"]) < float(row[col]) < float(row[col + "_hi"])


def test_compare_resolves_a_real_difference_and_not_a_twin(results, capsys):
    assert main(["compare", "--results", str(results), "bad", "good", "--format", "json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["rows"]) == 16 and all(r["difference"]["lo"] > 0 for r in out["rows"])  # worse everywhere
    assert all(r["drop"]["lo"] > 0 for r in out["drops"])  # corruptions cost both models ~1 m
    assert main(["compare", "--results", str(results), "twin", "good", "--format", "json"]) == 0
    twin = json.loads(capsys.readouterr().out)
    unresolved = [r for r in twin["rows"] if r["difference"]["lo"] <= 0 <= r["difference"]["hi"]]
    assert len(unresolved) >= len(twin["rows"]) * 0.8  # a twin is within noise (about 95 % of them)


def test_schema_1_cards_render_with_no_interval_and_gate_unchanged(results, tmp_path):
    old = to_schema_1(results, tmp_path / "old")
    assert {R.read_card(p)["schema_version"] for p in R.iter_card_files(old)} == {1}
    render_report(str(old), str(tmp_path / "rep"))
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    assert "†" in md and "no interval" in md and "schema-1" in md
    base = tmp_path / "b.json"
    assert main(["check", "--results", str(old), "--save-baseline", str(base)]) == 0
    assert main(["check", "--results", str(old), "--baseline", str(base)]) == 0
    assert main(["check", "--results", str(old), "--baseline", str(base), "--rule", "noise"]) == 0


def test_a_schema_1_baseline_gates_new_cards_of_a_limited_run(results, tmp_path, capsys):
    """An older baseline did not record which images a --limit run scored; the
    cards of schema 2 do (`images`, and so new keys): they still match on the
    rest of the identity and the number of images, metric by metric."""
    old = to_schema_1(results, tmp_path / "old")
    base = tmp_path / "b.json"
    assert main(["check", "--results", str(old), "--save-baseline", str(base)]) == 0
    b = json.loads(base.read_text())
    b["schema_version"] = 1
    for e in b["entries"]:
        e.pop("images"), e.pop("per_image", None)
    for a in b["aggregates"]:
        a.pop("images")
    base.write_text(json.dumps(b))
    new = tmp_path / "new"
    write_models(new, {"good": 0.0, "twin": 0.0, "bad": 1.5}, images=f"first{N}")
    capsys.readouterr()
    assert main(["check", "--results", str(new), "--baseline", str(base)]) == 0
    out = capsys.readouterr().out
    n = len(b['entries']) * 3 + len(b['aggregates'])
    assert f"{n} of {n} baseline values within tolerance" in out and "new" not in out and "missing" not in out


def shift(results, out, model, by, spread=0.0):
    """A copy of results where one model's per-image RMSE moved by `by` (plus noise)."""
    for p in R.iter_card_files(results):
        c = R.read_card(p)
        if c["model"]["name"] == model:
            v = C.per_image(c, "rmse")
            noise = np.random.default_rng(int(c["key"][:8], 16)).normal(0.0, spread, len(v))
            v = v + by + noise - noise.mean()  # the mean moves by exactly `by`
            c["per_image"]["metrics"]["rmse"] = C.encode(v)
            c["metrics"]["rmse"] = float(v.mean())
        R.write_card(c, out)
    return out


def test_the_noise_rule_fails_a_resolved_regression_and_passes_noise(results, tmp_path, capsys):
    base = tmp_path / "b.json"
    assert main(["check", "--results", str(results), "--save-baseline", str(base), "--tolerance", "0.001"]) == 0
    assert json.loads(base.read_text())["entries"][0]["per_image"]["ids_sha256"] == C.ids_sha256(IDS)
    # noise: every image moves at random; the mean by +0.02 m (beyond the 0.1 % tolerance), its interval spans 0
    noisy = shift(results, tmp_path / "noisy", "good", 0.02, spread=0.5)
    assert main(["check", "--results", str(noisy), "--baseline", str(base)]) == 1  # the fixed rule fails it
    capsys.readouterr()
    assert main(["check", "--results", str(noisy), "--baseline", str(base), "--rule", "noise"]) == 0
    out = capsys.readouterr().out
    assert "within noise" in out and "95 % interval of the change" in out
    # a real regression: every image 0.3 m worse
    worse = shift(results, tmp_path / "worse", "good", 0.3, spread=0.05)
    assert main(["check", "--results", str(worse), "--baseline", str(base), "--rule", "noise"]) == 1
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("regression") and " rmse " in x)
    lo, hi = (float(v) for v in line.split("[")[1].split("]")[0].split(","))
    assert 0.2 < lo < 0.3 < hi < 0.4


def test_a_697_image_card_stays_well_under_200_kB():
    rng = np.random.default_rng(0)
    ids = [f"2011_09_26_drive_0002_sync {i:010d} l" for i in range(697)]
    names = [*METRIC_NAMES, "fx_err", "fy_err", "cx_err", "cy_err"]
    c = card("m", "clean", None, 0.0)
    c["per_image"] = {"encoding": C.ENCODING, "n": 697, "ids_sha256": C.ids_sha256(ids),
                      "metrics": {m: C.encode(rng.random(697)) for m in names}}
    size = len(json.dumps(c, indent=2, sort_keys=True))
    assert size < 100_000, size
    assert np.array_equal(C.per_image(c, "fx_err"), C.decode(c["per_image"]["metrics"]["fx_err"]))


def test_the_robodepth_table_scores_as_robodepth_with_intervals(tmp_path):
    """KITTI-C's 18 x 5 severities: the report's RoboDepth table has mCE / mRR /
    RmCE as reporting/kitti_c_scores.py computes them from the cards, each with an
    interval, and RoboDepth's published rows beside it, without intervals."""
    from corruptions import KITTI_C_NAMES
    from robustbench_sfm.reporting.kitti_c_scores import kitti_c
    from robustbench_sfm.reporting.table_cells import row_label

    res = tmp_path / "kc"
    R.write_card(card("m", "clean", None, 0.0), res)
    for n in KITTI_C_NAMES:
        for s in range(1, 6):
            R.write_card(card("m", n, float(s), 0.5), res)
    render_report(str(res), str(tmp_path / "rep"))
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    row = next(line for line in md_table(md, "kitti_c").splitlines() if line.startswith("| m "))
    cells = [c.strip() for c in row.split("|")[2:-1]]
    df = R.load_cards(res)
    df["row"] = row_label(df)
    k = kitti_c(df)
    assert k.complete and cells[0].startswith(f"{k.mce:.3f} [") and cells[1].startswith(f"{k.mrr:.3f} [")
    assert cells[2].startswith(f"{k.rmce:.3f} [")
    published = md_table(md, "kitti_c_published")
    assert "| MonoDepth2 R18, Mono (baseline) | Mono | 640x192 | 100.000 | 84.460 | 100.000 |" in published
    assert "[" not in published.split("###")[0].split("\n![")[0]
