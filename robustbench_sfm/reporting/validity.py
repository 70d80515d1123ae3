"""The validity table: does the benchmark see robustness that is known to be there?

Each model with a known answer (models/zoo.py KNOWN_ANSWERS: the demo
monodepth2 trained with noise or blur augmentation or adversarially, or
behind a fixed blur) against its untrained twin, paired image by image:
RMSE of the known-answer model minus its twin's, on clean images, per
corruption family (the mean over the family's corruptions at severity 5)
and under the worst case at eps 4. Negative: the known-answer model is
better. The family it was built to resist is the expected effect; the
others are measured with no expectation. The verdict per row says whether
the benchmark resolves the built-in effect (its 95 % interval excludes 0,
on at least 30 images) and says so plainly where it does not.
"""
from __future__ import annotations

import pandas as pd

from .table_cells import Cell, minus

CLEAN, ATTACK = "clean", "worst case@4"


def family_difference(k: int):
    """f(*means) = mean of the first k means - mean of the other k (the known model's family cards, its twin's)."""
    def f(*means):
        return sum(means[:k]) / k - sum(means[k:]) / k

    f.__name__ = f"family_difference_{k}"
    return f


def _cards_by(df: pd.DataFrame, row: str) -> dict:
    part = df[df["row"] == row]
    return {(p, lv): k for p, lv, k in zip(part["perturbation"], part["level"], part["key"], strict=True)}


def validity_table(df: pd.DataFrame, metric: str = "rmse") -> pd.DataFrame:
    """Rows: 'known − twin (built for FAMILY)'; columns: clean, the four
    corruption families, the worst case at eps 4; cells: paired differences
    (attrs cells), the expected effect in attrs 'trained_for'."""
    from corruptions import GROUPS

    from ..models.zoo import KNOWN_ANSWERS

    rows = {r: m for r, m in zip(df["row"], df["model"], strict=True)} if len(df) else {}
    by_model: dict[str, str] = {}
    for r, m in rows.items():
        by_model.setdefault(m, r)
    t = pd.DataFrame(columns=[CLEAN, *GROUPS, ATTACK], dtype=float)
    cells, trained_for = {}, {}
    values = dict(zip(df["key"], df[metric], strict=True)) if metric in df else {}
    for name, (twin, resists, _how) in KNOWN_ANSWERS.items():
        if name not in by_model or twin not in by_model:
            continue
        mine, theirs = _cards_by(df, by_model[name]), _cards_by(df, by_model[twin])
        label = f"{name} − {twin} (built for {resists})"
        row = {}
        attack = [(n, 4.0) for n in ("worst_case", "worst_case_fast") if (n, 4.0) in mine and (n, 4.0) in theirs]
        pairs = {CLEAN: ([_clean(mine)], [_clean(theirs)]),
                 ATTACK: ([mine[w] for w in attack[:1]], [theirs[w] for w in attack[:1]]),
                 **{fam: ([mine.get((n, 5.0)) for n in names], [theirs.get((n, 5.0)) for n in names])
                    for fam, names in GROUPS.items()}}
        for col, (a, b) in pairs.items():
            if not a or any(k is None or values.get(k) is None or pd.isna(values.get(k)) for k in a + b):
                continue  # a family counts only when all its corruptions were measured on both
            if len(a) == 1:
                cells[(label, col)] = Cell(((a[0], metric), (b[0], metric)), minus)
                row[col] = values[a[0]] - values[b[0]]
            else:
                cells[(label, col)] = Cell(tuple((k, metric) for k in a + b), family_difference(len(a)))
                row[col] = sum(values[k] for k in a) / len(a) - sum(values[k] for k in b) / len(b)
        if not row:
            continue
        t.loc[label] = pd.Series(row, dtype=float)
        trained_for[label] = ATTACK if resists == "attacks" else resists
    if t.empty:
        return pd.DataFrame()
    t = t.dropna(axis=1, how="all")
    t.attrs = {"metric": metric, "cells": {k: v for k, v in cells.items() if k[1] in t.columns},
               "trained_for": trained_for, "after_intervals": add_verdicts}
    return t


def _clean(cards: dict) -> str | None:
    return next((k for (p, _lv), k in cards.items() if p == "clean"), None)


def add_verdicts(t: pd.DataFrame) -> None:
    """Per row, whether the benchmark sees the built-in effect (its paired interval
    below 0 on >= 30 images), from the intervals attach_intervals put on the table (attrs 'verdicts')."""
    out = {}
    for row, col in t.attrs.get("trained_for", {}).items():
        iv = t.attrs.get("intervals", {}).get((row, col))
        if iv is None or col not in t.columns or pd.isna(t.at[row, col]):
            out[row] = f"{col}: not measured"
        elif iv.resolved() and iv.hi < 0:
            out[row] = f"{col}: seen (better by {-iv.estimate:.3g}, interval [{iv.lo:.3g}, {iv.hi:.3g}])"
        elif iv.resolved():
            out[row] = f"{col}: NOT seen, resolved worse ({iv.estimate:+.3g})"
        else:
            why = "fewer than 30 images" if iv.available and iv.approximate else (
                "no interval: " + iv.why if not iv.available else "its interval includes 0")
            out[row] = f"{col}: NOT seen ({why}; {iv.estimate:+.3g})"
    t.attrs["verdicts"] = out
