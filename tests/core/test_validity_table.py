"""The validity table (reporting/validity.py): a known-answer model against
its twin, paired image by image. An effect built into the cards must be
reported as seen; an effect that is not there must be reported as not seen,
plainly."""
import numpy as np
from conftest import md_table, rmse_card

from corruptions import GROUPS, NAMES
from robustbench_sfm import cards as C
from robustbench_sfm import results as R
from robustbench_sfm.reporting.report import render_report

N = 60
IDS = [f"synthetic/test/{i:06d}" for i in range(N)]
HARD = np.random.default_rng(0).gamma(3.0, 2.0, N)  # per-image difficulty, shared by every model


#: what the zoo's known-answer models' cards say of them (model.meta; models/zoo.py KNOWN_ANSWERS)
KNOWN = {"monodepth2_noise_aug": ("monodepth2", "noise"), "monodepth2_blur_aug": ("monodepth2", "blur")}


def card(model, name, level, offset):
    noise = np.random.default_rng([sum(map(ord, model)), NAMES.index(name) if name in NAMES else 99])
    rmse = HARD + offset + noise.normal(0.0, 0.05, N)
    c = rmse_card(model, name, level, rmse, IDS, "ab" * 28 + f"{sum(map(ord, model)):08x}")
    if model in KNOWN:
        c["model"]["meta"] = {"twin": KNOWN[model][0], "built_to_resist": KNOWN[model][1]}
    return c


def write(results, model, clean, per_family):
    R.write_card(card(model, "clean", None, clean), results)
    for fam, names in GROUPS.items():
        for n in names:
            R.write_card(card(model, n, 5.0, 2.0 + per_family.get(fam, 0.0)), results)


def test_a_built_in_effect_is_seen_and_a_missing_one_is_said_to_be_missing(tmp_path):
    results = tmp_path / "results"
    write(results, "monodepth2", 0.0, {})
    write(results, "monodepth2_noise_aug", 0.1, {"noise": -0.8})  # better under noise, a little worse clean
    write(results, "monodepth2_blur_aug", 0.0, {})  # built for blur, but no effect in its cards
    render_report(str(results), str(tmp_path / "out"), resamples=2000)
    md = (tmp_path / "out" / "leaderboard.md").read_text()
    section = md_table(md, "validity")
    section = section[: section.index("\n### ", 5)] if "\n### " in section[5:] else section
    assert "monodepth2_noise_aug: noise: seen (better by 0.8" in section
    assert "monodepth2_blur_aug: blur: NOT seen (its interval includes 0" in section
    rows = {line.split("|")[1].strip().replace("\\_", "_"): [c.strip() for c in line.strip("|").split("|")[1:]]
            for line in section.splitlines() if line.startswith("| monodepth2")}
    assert list(rows) == ["monodepth2_noise_aug − monodepth2 (built for noise)",
                          "monodepth2_blur_aug − monodepth2 (built for blur)"]
    clean, noise, blur = rows["monodepth2_noise_aug − monodepth2 (built for noise)"][:3]
    assert clean.startswith("0.1") and noise.startswith("-0.8")  # clean +0.1 and noise -0.8, as built in
    assert abs(float(blur.split()[0])) < 0.05  # no difference built in under blur: none reported


def test_the_paper_s_orderings_are_checked_against_the_paired_cards(tmp_path):
    """The paper puts T,C below C,T (lower RMSE) under noise and under weather. Cards built so that tc is better
    under noise and worse under weather must read 'agrees' and 'contradicts'; equal clean cards 'not resolved'."""
    results = tmp_path / "results"
    write(results, "ct", 0.0, {})
    write(results, "tc", 0.0, {"noise": -1.0, "weather": 1.0})
    render_report(str(results), str(tmp_path / "out"), resamples=2000)
    md = (tmp_path / "out" / "leaderboard.md").read_text()
    section = md_table(md, "paper_claims")
    row = next(line for line in section.splitlines() if line.startswith("| ct − tc"))
    clean, noise, blur, weather = [c.strip() for c in row.strip("|").split("|")[1:5]]
    assert noise.startswith("1.0") and noise.endswith("✓ agrees")  # ct − tc = +1: the paper's side
    assert weather.startswith("-1.0") and weather.endswith("✗ contradicts")
    assert clean.endswith("· not resolved") and blur.endswith("· not resolved")
    assert "agrees 1, contradicts 1, not resolved 3" in section  # clean, blur, digital (no pgd cards)


def test_the_committed_demo_sees_every_built_in_effect_it_measured_on_enough_images():
    """reports/demo's cards: each known-answer model against monodepth2, paired. The noise- and blur-trained
    models and the blur pre-filter must be resolved better on the family they were built for (200 images), the
    adversarially trained one under the worst case at eps 4 (32 images; on the 8 of the other attack cards its
    interval was only approximate, and the verdict said so)."""
    import pandas as pd
    from conftest import ROOT

    from robustbench_sfm.reporting.evidence import Evidence
    from robustbench_sfm.reporting.table_cells import row_label
    from robustbench_sfm.reporting.tables import attach_intervals
    from robustbench_sfm.reporting.validity import validity_table

    cards = [c for c in R.load_cards_list(ROOT / "reports" / "demo" / "results")
             if c["dataset"]["split"] == "test" and c["protocol"].get("reference", "ground-truth") == "ground-truth"]
    df = pd.DataFrame([C.flatten_card(c) for c in cards])
    df["row"] = row_label(df)
    t = attach_intervals(validity_table(df), Evidence(cards, resamples=2000))
    verdicts = {row.split(" − ")[0]: text for row, text in t.attrs["verdicts"].items()}
    for model, family in (("monodepth2_noise_aug", "noise"), ("monodepth2_blur_aug", "blur"),
                          ("monodepth2_prefilter", "noise"), ("monodepth2_adv4", "worst case@4")):
        assert verdicts[model].startswith(f"{family}: seen"), (model, verdicts[model])
