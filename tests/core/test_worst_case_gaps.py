"""The worst-case gaps pair what they compare: each attack beside the worst case is taken from the worst card's
images, and APGD at a PGD's gradient count is compared with that PGD on APGD's own images."""
import pandas as pd
import pytest

from robustbench_sfm.reporting.table_cells import minus
from robustbench_sfm.reporting.tables import worst_case_gaps, worst_case_table


def card(key, name, images, n, rmse, row="m (1234abcd)"):
    return {"key": key, "row": row, "model": "m", "perturbation": name, "level": 4.0, "images": images,
            "n_images": n, "rmse": rmse, "images_still_improving": 0.0 if name.startswith("worst") else None}


def test_each_gap_pairs_cards_on_the_same_images():
    df = pd.DataFrame([
        card("w8", "worst_case_fast", "first8", 8, 9.0),
        card("g8", "pgd_gt", "first8", 8, 8.0), card("g32", "pgd_gt", "first32", 32, 8.5),
        card("a32", "apgd_gt", "first32", 32, 8.4),
        card("p32", "pgd", "first32", 32, 7.0), card("q32", "apgd", "first32", 32, 7.3),
    ])
    wc = worst_case_table(df, "rmse")
    assert wc.loc["m (1234abcd)", "pgd_gt@4"] == 8.0  # beside the worst case: its own 8 images
    gaps = worst_case_gaps(wc)
    cells = gaps.attrs["cells"]
    r = "m (1234abcd)"
    unequal = cells[(r, "worst - pgd_gt (unequal gradients)@4")]
    equal = cells[(r, "apgd_gt - pgd_gt (equal gradients)@4")]
    assert [k for k, _ in unequal.sources] == ["w8", "g8"] and unequal.f is minus
    assert [k for k, _ in equal.sources] == ["a32", "g32"]  # APGD's 32 images, not the worst card's 8
    assert gaps.at[r, "worst - pgd_gt (unequal gradients)@4"] == pytest.approx(1.0)
    assert gaps.at[r, "apgd_gt - pgd_gt (equal gradients)@4"] == pytest.approx(-0.1)
    assert gaps.at[r, "apgd - pgd (equal gradients)@4"] == pytest.approx(0.3)
    # no pgd card on the worst case's images: the unequal gap to pgd comes from its largest card
    assert [k for k, _ in cells[(r, "worst - pgd (unequal gradients)@4")].sources] == ["w8", "p32"]
