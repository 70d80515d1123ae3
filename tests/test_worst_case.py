"""The worst-case ensemble: per image the strongest attack, named; never below
pgd_gt; the gradient-free component where gradients vanish; budgets named."""
import numpy as np
import pytest
import torch
from conftest import md_table

import attacks
import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.harness.runner import benchmark
from robustbench_sfm.measure.worst_case import select_worst
from robustbench_sfm.suites import APGD_GT_PARAMS, CLEAN, PGD_GT_PARAMS, Perturbation, Suite, worst_case_perturbation
from robustbench_sfm.training.demo_zoo import demo_checkpoint


def test_per_image_worst_is_the_max_of_the_components_and_names_the_winner():
    scores = {"a": np.array([1.0, 5.0, 2.0, np.nan]), "b": np.array([3.0, 1.0, 2.0, 1.0]),
              "c": np.array([2.0, 4.0, 7.0, 0.5])}
    win = select_worst(scores)
    names = list(scores)
    assert [names[w] for w in win] == ["b", "a", "c", "b"]  # NaN never wins; each component wins somewhere
    table = np.stack(list(scores.values()), axis=1)
    assert np.allclose([table[i, w] for i, w in enumerate(win)], np.nanmax(table, axis=1))
    assert [names[w] for w in select_worst({"a": np.array([2.0]), "b": np.array([2.0])})] == ["a"]  # ties: first


def cards_by_name(results):
    return {c["perturbation"]["name"]: c for c in R.load_cards_list(results)}


@pytest.mark.parametrize("model", ["monodepth2", "tt_deit"])
def test_the_ensemble_is_never_below_pgd_gt_on_the_same_images(model, tmp_path):
    suite = Suite("wc-test", "1", "test", (CLEAN, Perturbation("attack", "pgd_gt", 4.0, PGD_GT_PARAMS),
                                            worst_case_perturbation(4.0, "fast")))
    benchmark(model, suite, limit=2, batch_size=2, results=str(tmp_path), progress=False, threads=1)
    c = cards_by_name(tmp_path)
    wc, gt, clean = c["worst_case_fast"], c["pgd_gt"], c["clean"]
    assert wc["per_image"]["ids_sha256"] == gt["per_image"]["ids_sha256"]
    a, b = rb.cards.per_image(wc, "rmse"), rb.cards.per_image(gt, "rmse")
    assert (a >= b - 1e-9).all() and wc["metrics"]["rmse"] >= gt["metrics"]["rmse"] > clean["metrics"]["rmse"]
    rec = wc["attack"]["worst_case"]
    assert len(rec["winners"]) == 2 and set(rec["winners"]) <= set(rec["wins"])
    assert rec["wins"][rec["winners"][0]] >= 1 and sum(rec["wins"].values()) == 2
    assert rec["component_rmse"]["pgd_gt"] == pytest.approx(gt["metrics"]["rmse"], rel=1e-6)
    assert max(rec["component_rmse"].values()) <= wc["metrics"]["rmse"] + 1e-9  # per-image max >= each mean
    assert rec["passes_per_image"]["backward"] > 0 and rec["budget"]["budget"] == "fast"
    # each component's passes, which add up to the ensemble's (plus one scoring forward pass per component)
    per = rec["component_passes_per_image"]
    assert set(per) == set(rec["component_rmse"]) and all(v > 0 for v in per.values())
    total = rec["passes_per_image"]["forward"] + rec["passes_per_image"]["backward"]
    assert sum(per.values()) + len(per) == pytest.approx(total)
    assert per["pgd_gt"] == 2 * attacks.kurakin_iterations(4.0)  # a gradient: a forward and a backward pass
    # the paper's PGD is a component (synthetic test frames have neighbours): never below it either
    assert "pgd" in rec["component_rmse"] and not rec["skipped"]
    # convergence evidence per image, and the record on the card once (not also in the perturbation's params)
    assert len(rec["still_improving"]) == 2 and all(isinstance(v, bool) for v in rec["still_improving"])
    assert rec["images_still_improving"] == sum(rec["still_improving"])
    assert "worst_case" not in wc["perturbation"]["params"] and wc["perturbation"]["params"]["iterations"] >= 1


def test_a_still_rising_apgd_component_is_continued_and_the_record_says_for_how_long():
    from robustbench_sfm.data.spec import open_dataset
    from robustbench_sfm.losses import LossConfig
    from robustbench_sfm.measure.depth_scoring import protocol_of
    from robustbench_sfm.measure.inputs import load_batch
    from robustbench_sfm.measure.worst_case import ensemble

    model = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", progress=False))).eval()
    data = open_dataset("synthetic", "test", size=tuple(model.input_size))
    (batch,) = load_batch(data, [0, 1], model.input_size)
    params = {**worst_case_perturbation(16.0, "fast").params, "components": ["apgd_rmse"], "restarts": 0}
    args = (model, batch, 16.0, params, "cpu", LossConfig(), protocol_of(data))
    _, _, short, _ = ensemble(*args, seed=0)
    _, _, longer, _ = ensemble(*args[:3], {**params, "apgd_extend": 40}, *args[4:], seed=0)
    assert short["continued"] == {"apgd_rmse": 0} and any(short["still_improving"])  # at eps 16 it still climbs
    assert 0 < longer["continued"]["apgd_rmse"] <= 40
    extra = longer["passes"]["backward"] - short["passes"]["backward"]  # each continuation: its iterations + its start
    assert longer["continued"]["apgd_rmse"] < extra <= longer["continued"]["apgd_rmse"] + 2
    a, b = np.array(longer["component_rmse"]["apgd_rmse"]), np.array(short["component_rmse"]["apgd_rmse"])
    assert (a >= b - 1e-4).all() and a.mean() > b.mean()  # continued from its best: never worse, here higher


def test_the_targeted_directions_are_optional_components_and_a_misspelt_one_is_refused():
    from robustbench_sfm.data.spec import open_dataset
    from robustbench_sfm.losses import LossConfig
    from robustbench_sfm.measure.depth_scoring import protocol_of
    from robustbench_sfm.measure.inputs import load_batch
    from robustbench_sfm.measure.worst_case import COMPONENTS, TARGETED, ensemble

    assert not set(TARGETED) & set(COMPONENTS)  # measured: they win no demo image (bench_worst_case --components)
    model = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", progress=False))).eval()
    data = open_dataset("synthetic", "test", size=tuple(model.input_size))
    (b,) = load_batch(data, [0, 1], model.input_size)
    params = {**worst_case_perturbation(4.0, "fast").params, "components": ["pgd_gt", *TARGETED]}
    _, _, rec, _ = ensemble(model, b, 4.0, params, "cpu", LossConfig(), protocol_of(data), seed=0)
    assert set(rec["component_rmse"]) == {"pgd_gt", *TARGETED} and rec["passes"]["backward"] > 0
    with pytest.raises(ValueError, match="unknown worst-case component 'apgd_rmes'"):
        ensemble(model, b, 4.0, {**params, "components": ["apgd_rmes"]}, "cpu", LossConfig(), protocol_of(data), 0)


class Recorder(torch.nn.Module):
    """Depth from a dropout layer that notes whether it ran in train mode."""

    def __init__(self):
        super().__init__()
        self.conv, self.drop, self.modes = torch.nn.Conv2d(3, 1, 3, padding=1), torch.nn.Dropout(0.5), []

    def forward(self, x):
        self.modes.append(self.training)
        return torch.nn.functional.softplus(self.drop(self.conv(x))) * 10 + 1


class GeneratorModules(rb.ModelAdapter):
    """An adapter whose modules() is a generator: consumed by the first attack that reads it."""

    name, input_size = "gen_modules", (96, 320)

    def __init__(self):
        self.net = Recorder()

    def depth(self, images):
        return self.net(images)

    def modules(self):
        yield self.net


def test_every_component_runs_the_model_in_eval_mode_even_when_modules_is_a_generator(tmp_path):
    adapter = GeneratorModules()
    adapter.net.train()
    suite = Suite("wc-gen", "1", "test", (CLEAN, worst_case_perturbation(4.0, "fast")))
    benchmark(adapter, suite, limit=2, batch_size=2, results=str(tmp_path), progress=False, threads=1)
    assert adapter.net.modes and not any(adapter.net.modes)  # no forward pass in train mode (dropout off)


def test_the_report_says_which_worst_cases_are_lower_bounds(tmp_path):
    import json

    from robustbench_sfm.cli import main

    suite = Suite("wc-rep", "1", "test", (CLEAN, Perturbation("attack", "pgd_gt", 4.0, PGD_GT_PARAMS),
                                           Perturbation("attack", "apgd_gt", 4.0, APGD_GT_PARAMS),
                                           worst_case_perturbation(4.0, "fast")))
    results = tmp_path / "r"
    benchmark("monodepth2", suite, limit=2, batch_size=2, results=str(results), progress=False, threads=1)
    path = next(p for p in results.rglob("worst_case_fast*.json"))
    card = json.loads(path.read_text())
    card["attack"]["worst_case"]["still_improving"] = [True, False]
    card["attack"]["worst_case"]["images_still_improving"] = 1
    path.write_text(json.dumps(card))
    assert main(["report", "--results", str(results), "--out", str(tmp_path / "rep")]) == 0
    md = (tmp_path / "rep" / "leaderboard.md").read_text()
    assert "worst case (label-based, fast: a lower bound)@4" in md
    section = md_table(md, "worst_case")
    assert "↑" in section and "a lower bound, its attack had not converged" in md
    assert "†" in section  # 2 images: no interval at all (approximate ones: tests/core/test_intervals.py)
    # the gaps, named by what they compare: APGD at pgd_gt's gradient count, and the worst case at its own
    cards = {p.name.split("_synthetic")[0].split("_v")[0]: json.loads(p.read_text()) for p in results.rglob("*.json")}
    by = {c["perturbation"]["name"]: c for c in cards.values() if c["perturbation"].get("level") == 4.0}
    assert by["apgd_gt"]["attack"]["iterations"] + 1 == attacks.kurakin_iterations(4.0)  # + its start: as many
    gaps = md_table(md, "worst_case_gaps")
    head = [c.strip() for c in gaps.split("\n| model")[1].split("\n")[0].split("|")]
    assert "apgd\\_gt - pgd\\_gt (equal gradients)@4" in head and "worst - pgd\\_gt (unequal gradients)@4" in head
    row = next(line for line in gaps.splitlines() if line.startswith("| monodepth2"))
    values = [float(c.split()[0].rstrip("†≈↑")) for c in row.split("|")[2:-1]]
    rmse = {n: by[n]["metrics"]["rmse"] for n in ("pgd_gt", "apgd_gt", "worst_case_fast")}
    expected = {"apgd\\_gt - pgd\\_gt (equal gradients)@4": rmse["apgd_gt"] - rmse["pgd_gt"],
                "worst - pgd\\_gt (unequal gradients)@4": rmse["worst_case_fast"] - rmse["pgd_gt"]}
    for name, value in expected.items():
        assert values[head[1:-1].index(name)] == pytest.approx(value, abs=2e-3)


class Quantised(rb.ModelAdapter):
    """The demo Monodepth2 with its depth quantised to 1/64 of its units (its
    median is ~0.28; the protocol median-scales): zero gradient everywhere."""

    def __init__(self):
        self.inner = rb.create_model("monodepth2", checkpoint=str(demo_checkpoint("monodepth2", progress=False)))
        self.input_size = self.inner.input_size
        self.name = "quantised"

    def depth(self, images):
        return (torch.round(self.inner.depth(images) * 64.0) / 64.0).clamp(min=1 / 64)

    def modules(self):
        return self.inner.modules()


def test_a_quantised_model_is_flagged_and_the_square_search_still_hurts(tmp_path):
    suite = Suite("wc-q", "1", "test", (CLEAN, worst_case_perturbation(8.0, "fast")))
    benchmark(Quantised(), suite, limit=2, batch_size=2, results=str(tmp_path), progress=False, threads=1)
    c = cards_by_name(tmp_path)
    wc = c["worst_case_fast"]
    assert wc["checks"]["nonzero_gradients"]["ok"] is False and "nonzero_gradients" in wc["flags"]
    rec = wc["attack"]["worst_case"]
    assert rec["wins"]["square_rmse"] >= 1
    assert rec["component_rmse"]["square_rmse"] > c["clean"]["metrics"]["rmse"]
    assert wc["metrics"]["rmse"] > c["clean"]["metrics"]["rmse"]


def test_budget_fast_names_its_cards_and_the_suite_runs_from_the_cli(tmp_path, rbsfm_env):
    from conftest import run_cli

    r = run_cli(["run", "--model", "monodepth2", "--suite", "worst-case", "--budget", "fast", "--eps", "1",
                 "--limit", "1", "--results", str(tmp_path / "r"), "--quiet"], env=rbsfm_env)
    assert r.returncode == 0, r.stderr
    c = cards_by_name(tmp_path / "r")
    assert set(c) == {"clean", "worst_case_fast"}
    assert c["worst_case_fast"]["perturbation"]["params"]["apgd_iterations"] == 10


def test_every_budget_names_its_cards_and_its_columns_and_only_the_fast_one_stops_early():
    from robustbench_sfm.errors import InputError
    from robustbench_sfm.reporting.table_formats import WORST_CASE_LABEL
    from robustbench_sfm.suites import BUDGETS, SUITES, WORST_CASE_NAMES, with_budget
    from robustbench_sfm.vocabulary import Budget

    for budget in Budget:
        names = {p.name for p in with_budget(SUITES["worst-case"], budget).perturbations if p.kind == "attack"}
        (name,) = names
        assert name in WORST_CASE_NAMES and str(budget) in WORST_CASE_LABEL[name]  # the column says its budget
        params = BUDGETS[budget]
        assert params["apgd_iterations"] >= (10 if budget == Budget.FAST else 100)  # AutoAttack's 100 unless fast
        assert (params.get("apgd_extend", 0) > 0) == (budget != Budget.FAST)  # fast: a lower bound by design
    assert "lower bound" in WORST_CASE_LABEL["worst_case_fast"]
    with pytest.raises(InputError, match="--budget"):
        with_budget(SUITES["worst-case"], "quick")


def test_the_committed_demo_attack_columns_rest_on_at_least_32_images():
    """Every attack column of the committed demo leaderboard (the worst case, pgd and pgd_gt at eps 4 and 16,
    the flips) comes, for each of the five demo models, from cards on at least 32 images: below 30 an interval
    is only approximate and no difference on it is called resolved."""
    import pandas as pd
    from conftest import ROOT

    from robustbench_sfm import cards as C
    from robustbench_sfm.reporting.tables import tables

    cards = [c for c in R.load_cards_list(ROOT / "reports" / "demo" / "results") if c["dataset"]["split"] == "test"
             and c["protocol"].get("reference", "ground-truth") == "ground-truth"]
    df = pd.DataFrame([C.flatten_card(c) for c in cards])
    board = tables(df)["leaderboard"]
    n = dict(zip(df["key"], df["n_images"], strict=True))
    columns = [c for c in board.columns if c.startswith(("worst case", "pgd", "µRMSE flip"))]
    assert len(columns) == 8  # worst case, pgd, pgd_gt at 4 and 16; flip H and V
    for model in ("monodepth2", "tc", "ct", "tt_deit", "tt_pvt"):
        (row,) = [r for r in board.index if r.split(" (")[0] == model]
        for col in columns:
            fewest = min(n[k] for k, _ in board.attrs["cells"][(row, col)].sources)
            assert fewest >= 32, (model, col, fewest)


def _worst_of_each_image(results, limit, **kw):
    from robustbench_sfm import results as R
    from robustbench_sfm.cards import per_image
    from robustbench_sfm.harness import benchmark

    benchmark("monodepth2", "worst-case", eps="4", budget="fast", limit=limit, results=str(results), progress=False,
              **kw)
    card = next(c for c in R.load_cards_list(results) if c["perturbation"]["name"] == "worst_case_fast")
    return card, per_image(card, "rmse")


def _same_worst_cases(cards: dict) -> None:
    import numpy as np

    first = min(cards)
    for b in cards:  # the draws are the same bits (tests/core/test_attacks.py); a batched convolution's round-off,
        # which sign gradients amplify, is what is left: measured 0.12 % at most (the gate allows attack cards 1 %)
        np.testing.assert_allclose(cards[b][1], cards[first][1], rtol=5e-3)
    assert len({c["key"] for c, _ in cards.values()}) == 1  # the batch size is not in the key: rightly so now


def test_an_images_worst_case_depends_on_nothing_but_the_image(tmp_path):
    """Random starts and square-search draws come from each image's own stream: the per-image worst case is
    the same at batch sizes 1 and 2 (it differed by up to 4.5 % per image when the draws were the batch's;
    1, 2 and 4: the slow twin below), and the same images under two folder names give the same card (it
    differed by up to 3.9 %); the card says how far apart its APGD starts ended."""
    import shutil

    import numpy as np
    from PIL import Image

    cards = {b: _worst_of_each_image(tmp_path / f"b{b}", 2, batch_size=b) for b in (1, 2)}
    _same_worst_cases(cards)
    spread = cards[2][0]["attack"]["worst_case"]["start_spread"]["apgd_rmse"]
    assert len(spread["per_image"]) == 2 and 0 <= spread["mean"] <= spread["max"]
    mine, rng = tmp_path / "mine", np.random.default_rng(0)
    for sub in ("images", "depth"):
        (mine / sub).mkdir(parents=True)
    for i in range(2):
        Image.fromarray(rng.integers(0, 256, (96, 320, 3), dtype=np.uint8)).save(mine / "images" / f"{i:03d}.png")
        np.save(mine / "depth" / f"{i:03d}.npy", rng.uniform(3.0, 40.0, (96, 320)).astype(np.float32))
    theirs = tmp_path / "theirs"
    shutil.copytree(mine, theirs)
    a, va = _worst_of_each_image(tmp_path / "fa", 2, data=f"folder:{mine}", checkpoint="demo")
    b, vb = _worst_of_each_image(tmp_path / "fb", 2, data=f"folder:{theirs}", checkpoint="demo")
    assert a["key"] == b["key"]
    np.testing.assert_array_equal(va, vb)


@pytest.mark.slow
def test_an_images_worst_case_is_the_same_at_batch_sizes_1_2_and_4(tmp_path):
    _same_worst_cases({b: _worst_of_each_image(tmp_path / f"b{b}", 4, batch_size=b) for b in (1, 2, 4)})
