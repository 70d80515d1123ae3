"""The validity table: does the benchmark see robustness that is known to be there?

Each model with a known answer (its cards' `model.meta` name its `twin` and
what it was `built_to_resist`: models/zoo.py KNOWN_ANSWERS; the demo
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

from ..suites import WORST_CASE_NAMES
from .table_cells import cards_by_perturbation, difference_cell, difference_table, first_row_of_model

CLEAN, ATTACK = "clean", "worst case@4"


def validity_table(df: pd.DataFrame, metric: str = "rmse") -> pd.DataFrame:
    """Rows: 'known − twin (built for FAMILY)'; columns: clean, the four
    corruption families, the worst case at eps 4; cells: paired differences
    (attrs cells), the expected effect in attrs 'trained_for'."""
    from corruptions import GROUPS

    if metric not in df or "model_twin" not in df:
        return pd.DataFrame()
    by_model = first_row_of_model(df)
    values = dict(zip(df["key"], df[metric], strict=True))
    rows, cells, trained_for = {}, {}, {}
    for name, twin, resists in known_answers(df):
        if name not in by_model or twin not in by_model:
            continue
        mine, theirs = cards_by_perturbation(df, by_model[name]), cards_by_perturbation(df, by_model[twin])
        label = f"{name} − {twin} (built for {resists})"
        attack = [(n, 4.0) for n in WORST_CASE_NAMES if (n, 4.0) in mine and (n, 4.0) in theirs][:1]
        wanted = {CLEAN: [("clean", None)], ATTACK: attack,
                  **{fam: [(n, 5.0) for n in names] for fam, names in GROUPS.items()}}
        rows[label] = {}
        for col, perts in wanted.items():  # a family counts only when all its corruptions were measured on both
            found = difference_cell([mine.get(p) for p in perts], [theirs.get(p) for p in perts], metric, values)
            if found is not None:
                cells[(label, col)], rows[label][col] = found
        trained_for[label] = ATTACK if resists == "attacks" else resists
    return difference_table(rows, [CLEAN, *GROUPS, ATTACK], cells, metric,
                            trained_for={r: c for r, c in trained_for.items() if rows[r]},
                            after_intervals=add_verdicts)


def known_answers(df: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(model, its twin, what it was built to resist) of every model whose cards say so: in the table's
    column order of what they resist (the corruption families, then attacks), then by name."""
    from corruptions import GROUPS

    if "model_built_to_resist" not in df:
        return []
    part = df.dropna(subset=["model_twin", "model_built_to_resist"])
    found = {(str(m), str(t), str(r)) for m, t, r in
             zip(part["model"], part["model_twin"], part["model_built_to_resist"], strict=True)}
    order = [*GROUPS, "attacks"]
    return sorted(found, key=lambda f: (order.index(f[2]) if f[2] in order else len(order), f[0]))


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
