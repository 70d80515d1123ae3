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
from .table_cells import Cell, minus
from .validity import family_difference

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

    if metric != "rmse" or not len(df):
        return pd.DataFrame()  # the paper reports RMSE
    published = {r["model"]: r for r in load_published()["rows"]}
    rows_of = {}
    for r, m in zip(df["row"], df["model"], strict=True):
        rows_of.setdefault(m, r)
    present = [m for m in PAPER_ROWS if m in rows_of and PAPER_ROWS[m] in published]
    values = dict(zip(df["key"], df[metric], strict=True))
    pgd_col = f"pgd@{PGD_EPS:g}"
    cols = ["clean", *GROUPS, pgd_col]
    t = pd.DataFrame(columns=cols, dtype=float)
    cells, sign = {}, {}
    for a, b in itertools.combinations(present, 2):
        ka, kb = _cards(df, rows_of[a]), _cards(df, rows_of[b])
        label = f"{a} − {b} (paper: {PAPER_ROWS[a]} − {PAPER_ROWS[b]})"
        row = {}
        for col in cols:
            wanted = [("clean", None)] if col == "clean" else [("pgd", PGD_EPS)] if col == pgd_col else \
                [(n, 5.0) for n in GROUPS[col]]
            xa, xb = [ka.get(w) for w in wanted], [kb.get(w) for w in wanted]
            pa, pb = _paper_value(published[PAPER_ROWS[a]], col, GROUPS), _paper_value(published[PAPER_ROWS[b]], col,
                                                                                       GROUPS)
            if pa is None or pb is None or pa == pb or any(k is None or pd.isna(values.get(k)) for k in xa + xb):
                continue
            if len(xa) == 1:
                cells[(label, col)] = Cell(((xa[0], metric), (xb[0], metric)), minus)
            else:
                cells[(label, col)] = Cell(tuple((k, metric) for k in xa + xb), family_difference(len(xa)))
            row[col] = sum(values[k] for k in xa) / len(xa) - sum(values[k] for k in xb) / len(xb)
            sign[(label, col)] = -1 if pa < pb else 1
        if row:
            t.loc[label] = pd.Series(row, dtype=float)
    if t.empty:
        return pd.DataFrame()
    t = t.dropna(axis=1, how="all")
    t.attrs = {"metric": metric, "cells": {k: v for k, v in cells.items() if k[1] in t.columns},
               "paper_sign": sign, "after_intervals": add_verdicts}
    return t


def _cards(df: pd.DataFrame, row: str) -> dict:
    part = df[df["row"] == row]
    return {(p, None if pd.isna(lv) else float(lv)): k
            for p, lv, k in zip(part["perturbation"], part["level"], part["key"], strict=True)}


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
