"""The paper's claims on the measured models: does the embedded world reproduce them?

For every pair of models that both the paper (published.json: MT-SfMLearner's
KITTI figures) and the cards have, and for clean images, each corruption
family (the mean over its corruptions at severity 5) and PGD at eps 4, the
paper's ordering (which of the two has the lower RMSE) against the cards'
paired difference: *agrees* (the paired 95 % interval, on at least 30 images,
excludes 0 on the paper's side), *contradicts* (it excludes 0 on the other
side) or *not resolved*. Nothing is tuned to agree: this is the honest
answer to "does the embedded world reproduce the paper?".
"""
from __future__ import annotations

import itertools

import pandas as pd

from .published import load_published
from .table_cells import cards_by_perturbation, difference_cell, difference_table, first_row_of_model

#: measured model name -> the paper's row name (published.json)
PAPER_ROWS = {"ct": "C,T", "tc": "T,C", "tt_deit": "T,T DeiT", "tt_pvt": "T,T PVT-b4", "cc": "C,C"}
PGD_EPS = 4.0
AGREES, CONTRADICTS, UNRESOLVED = "✓ agrees", "✗ contradicts", "· not resolved"


def _paper_value(row: dict, col: str, groups: dict) -> float | None:
    if col == "clean":
        return row.get("clean")
    if col == f"pgd@{PGD_EPS:g}":
        return row.get(f"pgd@{PGD_EPS:g}")
    names = groups[col]
    values = [row.get(n) for n in names]
    return None if any(v is None for v in values) else sum(values) / len(values)


def paper_claims_table(df: pd.DataFrame, metric: str = "rmse") -> pd.DataFrame:
    """Rows 'A − B (paper: A, B)'; columns clean, noise, blur, weather, digital, pgd@4; cells the
    cards' paired difference A − B (attrs cells), the paper's sign in attrs 'paper_sign'."""
    from corruptions import GROUPS

    if metric != "rmse" or not len(df) or metric not in df:
        return pd.DataFrame()  # the paper reports RMSE (cards without it: nothing to compare)
    published = {r["model"]: r for r in load_published()["rows"]}
    rows_of = first_row_of_model(df)
    present = [m for m in PAPER_ROWS if m in rows_of and PAPER_ROWS[m] in published]
    values = dict(zip(df["key"], df[metric], strict=True))
    pgd_col = f"pgd@{PGD_EPS:g}"
    wanted = {"clean": [("clean", None)], **{fam: [(n, 5.0) for n in names] for fam, names in GROUPS.items()},
              pgd_col: [("pgd", PGD_EPS)]}
    rows, cells, sign = {}, {}, {}
    for a, b in itertools.combinations(present, 2):
        ka, kb = cards_by_perturbation(df, rows_of[a]), cards_by_perturbation(df, rows_of[b])
        label = f"{a} − {b} (paper: {PAPER_ROWS[a]} − {PAPER_ROWS[b]})"
        rows[label] = {}
        for col, perts in wanted.items():
            pa, pb = (_paper_value(published[PAPER_ROWS[m]], col, GROUPS) for m in (a, b))
            found = difference_cell([ka.get(p) for p in perts], [kb.get(p) for p in perts], metric, values)
            if pa is None or pb is None or pa == pb or found is None:
                continue
            cells[(label, col)], rows[label][col] = found
            sign[(label, col)] = -1 if pa < pb else 1
    return difference_table(rows, list(wanted), cells, metric, paper_sign=sign, after_intervals=add_verdicts)


def add_verdicts(t: pd.DataFrame) -> None:
    """Each cell's verdict against the paper's sign (attrs 'cell_marks') and the tally (attrs 'verdicts')."""
    marks, tally = {}, {AGREES: 0, CONTRADICTS: 0, UNRESOLVED: 0}
    for key, s in t.attrs.get("paper_sign", {}).items():
        iv = t.attrs.get("intervals", {}).get(key)
        if key[1] not in t.columns or iv is None:
            continue
        if iv.resolved() and (iv.hi < 0) == (s < 0):
            marks[key] = AGREES
        elif iv.resolved():
            marks[key] = CONTRADICTS
        else:
            marks[key] = UNRESOLVED
        tally[marks[key]] += 1
    t.attrs["cell_marks"] = marks
    t.attrs["verdicts"] = {"the paper's orderings": ", ".join(f"{k.split(' ', 1)[1]} {v}" for k, v in tally.items())}
