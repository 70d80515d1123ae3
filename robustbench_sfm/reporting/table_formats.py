"""A table as text: Markdown (escaped), LaTeX (booktabs; per numeric column the best value bold, the second
underlined: the direction comes from the metric table, metrics/table.py) and the flat CSV form with
`<column>_lo` / `<column>_hi`; each number with its 95 % interval, or marked as having none; and the marks and
labels the page shares with them."""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..metrics.table import CLOSER_TO_ZERO, HIGHER, NEITHER, better
from .choice import STALE
from .intervals import APPROXIMATE
from .text_tables import markdown_table, md_escape  # noqa: F401 - md_escape: the tables' own escaping, shared

#: the worst-case columns say what they use (GT labels) and which budget ran; a fast one is a lower bound
WORST_CASE_LABEL = {"worst_case_thorough": "worst case (label-based, thorough)",
                    "worst_case": "worst case (label-based, standard)",
                    "worst_case_fast": "worst case (label-based, fast: a lower bound)"}


NOT_CONVERGED = "↑"  # a worst case whose winning attack was still improving: a lower bound


# ------------------------------------------------------------------ text formats
def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return f"{v:.3f}"
    return str(v)


def col_label(c) -> str:
    if isinstance(c, tuple):
        return " ".join(col_label(x) for x in c)
    return f"{c:g}" if isinstance(c, float) else str(c)


NO_INTERVAL = "†"  # marks a measured number without an interval (its legend says why)
SHARED = "∩"  # '∩N' after an interval: a comparison on the N images both its cards scored (they scored more)


def has_stale(tables) -> bool:
    """Whether any cell of these tables comes from an older suite version's card (the legend says °)."""
    return any(t.attrs.get("stale") for t in tables)


def has_partial(tables) -> bool:
    """Whether any cell of these tables rests on fewer images than its cards scored (the legend says ∩)."""
    return any(iv.of for t in tables for iv in t.attrs.get("intervals", {}).values())


def interval_of(t: pd.DataFrame, row, col):
    return t.attrs.get("intervals", {}).get((row, col))


def cell_text(t: pd.DataFrame, row, col, v) -> str:
    """A number with its 95 % interval ('8.523 [8.391, 8.660]'), or marked as
    having none ('8.523†'); the rank column shows its band ('1–3')."""
    if col == "rank" and row in t.attrs.get("rank_bands", {}):
        lo, hi = t.attrs["rank_bands"][row]
        return f"{lo}" if lo == hi else f"{lo}–{hi}"
    if (row, col) in t.attrs.get("fixed_text", {}):  # e.g. the baseline model's own mCE: 100 by definition
        return t.attrs["fixed_text"][(row, col)]
    text = _fmt(v)
    if (row, col) in t.attrs.get("stale", ()):
        text += STALE
    if (row, col) in t.attrs.get("lower_bounds", {}):
        text += NOT_CONVERGED
    iv = interval_of(t, row, col)
    if iv is None or text == "–":
        return text
    mark = t.attrs.get("cell_marks", {}).get((row, col))  # a verdict on the cell (the paper's claims)
    shared = f" {SHARED}{iv.n}" if iv.of else ""
    if not iv.available:
        return text + NO_INTERVAL + shared + (f" {mark}" if mark else "")
    return (f"{text} {APPROXIMATE if iv.approximate else ''}[{iv.lo:.3f}, {iv.hi:.3f}]{shared}"
            + (f" {mark}" if mark else ""))


def shown_label(t: pd.DataFrame, c) -> str:
    """A column's title as every output shows it (a table may relabel columns: attrs['labels'])."""
    return t.attrs.get("labels", {}).get(c, col_label(c))


def markdown(t: pd.DataFrame) -> str:
    rows = [[col_label(idx), *(cell_text(t, idx, c, v) for c, v in zip(t.columns, row.values, strict=True))]
            for idx, row in t.iterrows()]
    return markdown_table(["model", *(shown_label(t, c) for c in t.columns)], rows)


def why_no_interval(t: pd.DataFrame) -> list[str]:
    """The reasons some of the table's numbers have no interval (for the legend)."""
    return sorted({iv.why for iv in t.attrs.get("intervals", {}).values() if not iv.available and iv.why})


def incomplete_reason(aggregate: str, missing: list) -> str:
    """Why an aggregate is left empty, in words: the cards it still needs, or the reason it names
    (aggregates.robustness_table lists either)."""
    from ..metrics.table import label

    name = label(aggregate)
    reasons = [str(m) for m in missing if " " in str(m)]
    if reasons:
        return f"{name} not computed: " + "; ".join(reasons)
    parts = [str(m) for m in missing]
    shown = ", ".join(parts[:4]) + (f" and {len(parts) - 4} more" if len(parts) > 4 else "")
    return f"{name} not computed: {len(parts)} of its cards {'is' if len(parts) == 1 else 'are'} missing ({shown})"


def row_caveats(t: pd.DataFrame) -> str:
    """The table's per-row caveats in one line (e.g. a RoboDepth score not comparable with RoboDepth's table)."""
    notes = t.attrs.get("row_notes", {})
    return "; ".join(f"{r}: {n}" for r, n in notes.items())


def with_interval_columns(t: pd.DataFrame) -> pd.DataFrame:
    """The table for CSV: each column with intervals followed by `<column>_lo` and `<column>_hi`
    (and a `note` column where rows carry caveats)."""
    flat: dict[str, list] = {}  # built whole, then one frame (a wide table inserted column by column fragments)
    for c in t.columns:
        name = shown_label(t, c)
        flat[name] = [cell_text(t, r, c, v) if c == "rank" else v for r, v in t[c].items()]
        ivs = [interval_of(t, r, c) for r in t.index]
        if any(iv is not None for iv in ivs):
            flat[f"{name}_lo"] = [iv.lo if iv is not None else None for iv in ivs]
            flat[f"{name}_hi"] = [iv.hi if iv is not None else None for iv in ivs]
            if any(iv is not None and iv.approximate for iv in ivs):  # fewer than 30 images
                flat[f"{name}_approximate"] = [bool(iv is not None and iv.approximate) for iv in ivs]
    if t.attrs.get("row_notes"):
        flat["note"] = [t.attrs["row_notes"].get(r, "") for r in t.index]
    return pd.DataFrame(flat, index=t.index)


def latex_escape(s) -> str:
    out = str(s)
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"), ("#", r"\#"), ("_", r"\_"),
                 ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\textasciicircum{}"),
                 ("µ", r"$\mu$")):
        out = out.replace(a, b) if a != "\\" else out.replace(a, "\0")
    return out.replace("\0", r"\textbackslash{}")


def column_metric(t: pd.DataFrame, column) -> str | None:
    """The metric a table column shows: the leaderboard names each column's,
    the other tables show one metric throughout (attrs 'metric')."""
    return t.attrs.get("metrics", {}).get(column, t.attrs.get("metric"))


def best_marks(t: pd.DataFrame) -> dict:
    """(row, column) -> 'best' | 'second' per numeric column of at least two
    values, in the direction the metric table gives (none for a column whose
    metric has no better direction)."""
    marks: dict = {}
    for c in t.columns:
        direction = better(column_metric(t, c))
        vals = pd.to_numeric(t[c], errors="coerce")
        if direction == NEITHER or vals.notna().sum() < 2:
            continue
        key = vals.abs() if direction == CLOSER_TO_ZERO else vals
        order = key.sort_values(ascending=direction != HIGHER).dropna().index
        marks[(order[0], c)], marks[(order[1], c)] = "best", "second"
    return marks


def latex(t: pd.DataFrame) -> str:
    """booktabs; per numeric column the best value bold, the second
    underlined; a number with an interval is followed by ± half its width."""
    cols = list(t.columns)
    marks = {k: {"best": "textbf", "second": "underline"}[v] for k, v in best_marks(t).items()}
    lines = [r"\begin{tabular}{l" + "r" * len(cols) + "}", r"\toprule",
             "model & " + " & ".join(latex_escape(shown_label(t, c)) for c in cols) + r" \\", r"\midrule"]
    for idx, row in t.iterrows():
        cells = []
        for c, v in zip(cols, row.values, strict=True):
            s = latex_escape(cell_text(t, idx, c, v) if c == "rank" else _fmt(v))
            s = f"\\{marks[(idx, c)]}{{{s}}}" if (idx, c) in marks else s
            iv = interval_of(t, idx, c)
            if iv is not None and _fmt(v) != "–":  # +- half the 95 % interval, or the no-interval mark
                s += f"$\\pm${(iv.hi - iv.lo) / 2:.3f}" if iv.available else r"$^{\dagger}$"
                s += r"$^{\approx}$" if iv.approximate else ""
            cells.append(s)
        note = r"$^{\ast}$" if idx in t.attrs.get("row_notes", {}) else ""
        lines.append(latex_escape(col_label(idx)) + note + " & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if t.attrs.get("row_notes"):  # the caveats travel with the table (e.g. not comparable with RoboDepth's)
        lines += [r"\par\footnotesize $^{\ast}$ " + latex_escape(row_caveats(t))]
    return "\n".join(lines) + "\n"
