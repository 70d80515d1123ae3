"""RoboDepth's KITTI-C arithmetic to the last printed digit: its published
per-severity tables of three models (transcribed in tests/data/robodepth/,
with their source) go in as cards, through the same `kitti_c` that scores
measured cards, and their published mCE / RmCE / mRR come out."""
import json
from pathlib import Path

import pandas as pd
import pytest

from corruptions import KITTI_C_NAMES
from robustbench_sfm.reporting.kitti_c_scores import kitti_c

DATA = json.loads((Path(__file__).parents[1] / "data" / "robodepth" / "kitti_c_per_level.json").read_text())
MODELS = [m for m in DATA if not m.startswith("_")]


def as_cards(levels: dict) -> pd.DataFrame:
    """One card row per (corruption, severity) and clean, as results.load_cards gives them."""
    rows = [{"perturbation": "clean", "level": float("nan"), "abs_rel": levels["clean"][0],
             "a1": levels["clean"][1], "key": "clean"}]
    for name in KITTI_C_NAMES:
        for s, (abs_rel, a1) in enumerate(levels[name], 1):
            rows.append({"perturbation": name, "level": float(s), "abs_rel": abs_rel, "a1": a1, "key": f"{name}{s}"})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("model", MODELS)
def test_published_tables_reproduce_robodepths_scores_to_every_printed_digit(model):
    entry = DATA[model]
    k = kitti_c(as_cards(entry["levels"]))
    assert k.complete
    digits = 3 if model.startswith("MonoDepth2") else 4  # the baseline's page prints 1.000
    for name, value in entry["published"].items():
        assert f"{getattr(k, name) / 100:.{digits}f}" == f"{value:.{digits}f}", (model, name, getattr(k, name))


def test_the_baseline_scored_against_itself_is_100_exactly_and_unrounded_it_is_not():
    k = kitti_c(as_cards(DATA["MonoDepth2_mono_640x192"]["levels"]))
    assert k.mce == pytest.approx(100.0, abs=1e-9) and k.rmce == pytest.approx(100.0, abs=1e-9)
    assert f"{k.mrr:.2f}" == "84.46"  # RoboDepth's README row
    assert abs(k.raw["mce"] - 100.0) > 0.03, "the unrounded path differs: the rounding is what reproduces"


#: MonoViT's DEE2 row on its page, in KITTI_C_NAMES order (brightness ... jpeg_compression)
MONOVIT_DEE2 = [0.106, 0.243, 0.116, 0.213, 0.275, 0.119, 0.180, 0.204, 0.163, 0.179, 0.118, 0.146, 0.310, 0.293,
                0.271, 0.290, 0.162, 0.154]


def test_the_published_dee2_of_every_corruption_comes_out():
    k = kitti_c(as_cards(DATA["MonoViT_mono_640x192"]["levels"]))
    assert [k.dee2[c] for c in KITTI_C_NAMES] == MONOVIT_DEE2 and k.clean == 0.099
    assert k.dee1["dark"] == 0.485 and k.dee3["snow"] == 0.320


def test_robodepths_whole_table_is_there_and_agrees_with_itself_but_for_two_noted_rows():
    """All 37 KITTI-C rows of RoboDepth's table, with modality and resolution; its arithmetic on each row's
    listed DEE2 gives the listed mCE / mRR to the printed digit, except where the notes say it does not."""
    from robustbench_sfm.reporting.kitti_c_scores import scores
    from robustbench_sfm.reporting.published import load_published

    published = load_published()
    rows, notes = published["robodepth_kitti_c"], published["robodepth_kitti_c_notes"]
    assert len(rows) == 37 and len({r["model"] for r in rows}) == 37
    assert {r["modality"] for r in rows} == {"Mono", "Stereo", "M+S"}
    assert sum(r["resolution"] == "1024x320" for r in rows) == 11
    disagree = []
    for r in rows:
        s = scores({c: r["dee2"][c] for c in KITTI_C_NAMES}, r["dee2"]["clean"])
        if f"{s['mce']:.2f}" != f"{r['mce']:.2f}" or f"{s['mrr']:.2f}" != f"{r['mrr']:.2f}":
            disagree.append(r["model"])
    assert sorted(disagree) == sorted(k for k in notes if "not what its listed" in notes[k])


def test_dee1_and_dee3_ce_tables_stand_beside_dee2():
    from robustbench_sfm.reporting.kitti_c_tables import kitti_c_ce_table

    cards = as_cards(DATA["MonoViT_mono_640x192"]["levels"]).assign(row="monovit")
    for which, published in ((1, 0.7932), (3, 0.7353)):  # its page: mCE_1, mCE_3
        t = kitti_c_ce_table(cards, which)
        assert f"{t.loc['monovit', f'mCE{which}'] / 100:.4f}" == f"{published:.4f}"
        assert ("monovit", f"mCE{which}") in t.attrs["cells"] and ("monovit", "dark") in t.attrs["cells"]
