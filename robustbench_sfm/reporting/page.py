"""The leaderboard page: one self-contained static `index.html` (inline CSS
and JS, figures as files beside it, nothing fetched at view time).

The page is a Jinja2 template (templates/leaderboard.html.j2, with its
leaderboard.css and leaderboard.js) rendered with autoescaping on, so every
text that comes from a card is escaped (a plugin can name itself anything);
this module only turns the report's tables into plain rows and cells.
Columns sort on click, and `index.html#sort=<column>` (add `-desc`) opens the
page sorted, so a sorted view can be linked. Published figures are shown
apart, labelled as reported by the papers, never ranked with measured rows.
"""
from __future__ import annotations

import time
from functools import cache
from pathlib import Path

import numpy as np
import pandas as pd

from ..metrics.table import label, metric
from .choice import STALE
from .intervals import APPROXIMATE, SMALL_SAMPLE
from .table_cells import row_label
from .table_formats import (
    NOT_CONVERGED,
    SHARED,
    best_marks,
    col_label,
    column_metric,
    has_partial,
    has_stale,
    incomplete_reason,
)

TEMPLATES = Path(__file__).with_name("templates")


@cache
def _environment():
    from jinja2 import Environment, FileSystemLoader, StrictUndefined, select_autoescape

    return Environment(loader=FileSystemLoader(TEMPLATES), autoescape=select_autoescape(default=True),
                       undefined=StrictUndefined, keep_trailing_newline=True)


def _slug(c) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in str(c)).strip("_").lower()


def _cell(v, flag: str = "", mark: str = "", iv=None, versus: str = "", stale: bool = False,
          lower_bound: str = "") -> dict:
    """data-v (what sorting reads: the estimate), the text shown, and the
    interval as a second line with its details on hover. One mark per meaning: ``flag`` (⚑) failed
    effect checks, ``lower_bound`` (↑) an attack that had not converged."""
    if v is None or (isinstance(v, (float, np.floating)) and not np.isfinite(v)):
        return {"na": True}
    cell = {"na": False, "flag": "", "mark": "", "ci": "", "title": "", "versus": "", "versus_title": "",
            "lower_bound": lower_bound}
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return {**cell, "v": str(int(v)), "text": str(int(v))}
    if not isinstance(v, (float, np.floating)):
        return {**cell, "v": str(v), "text": str(v)}
    cell.update(v=f"{float(v):.6g}", text=f"{float(v):.3f}" + (STALE if stale else ""), flag=flag, mark=mark)
    if iv is not None and iv.available:
        cell["ci"] = f"{APPROXIMATE if iv.approximate else ''}[{iv.lo:.3f}, {iv.hi:.3f}]"
        cell["title"] = f"95 % interval {iv.lo:.4f}–{iv.hi:.4f}, standard error {iv.se:.4f} (BCa, {iv.n} units)"
        if iv.of:
            cell["ci"] += f" {SHARED}{iv.n}"
            cell["title"] += f"; {iv.partial}"
        if iv.approximate:
            cell["title"] += f"; approximate: fewer than {SMALL_SAMPLE} units, its coverage is below 95 %"
    elif iv is not None:
        cell["ci"] = "no interval" + (f" {SHARED}{iv.n}" if iv.of else "")
        cell["title"] = f"no interval: {iv.why}" + (f"; {iv.partial}" if iv.of else "")
    if versus:
        cell["versus"] = "▲" if versus == "+" else "▼"
    return cell


def _breakable(text: str):
    """A column title that may wrap after an underscore or @ (a long corruption name never runs into the next
    column), escaped: card text is never markup."""
    from markupsafe import Markup, escape

    return Markup(str(escape(text)).replace("_", "_<wbr>").replace("@", "@<wbr>"))


def table_context(t: pd.DataFrame, flags: dict | None = None, css: str = "sortable", marks: bool = True) -> dict:
    """A table as rows of cells; flags[(row, column)] puts a flag with its
    tooltip beside the number; the best / second value of a column is marked."""
    flags = flags or {}
    lower = {(r, col_label(c)): why for (r, c), why in t.attrs.get("lower_bounds", {}).items()}
    best = best_marks(t) if marks else {}
    intervals, vs = t.attrs.get("intervals", {}), t.attrs.get("versus", {})
    vs_model = str(t.attrs.get("versus_model", "")).split(" (")[0]
    bands, fixed, labels = t.attrs.get("rank_bands", {}), t.attrs.get("fixed_text", {}), t.attrs.get("labels", {})
    columns = []
    for c in t.columns:
        m = metric(column_metric(t, c) or "")
        columns.append({"slug": _slug(col_label(c)), "label": _breakable(labels.get(c, col_label(c))),
                        "title": m.describe() if m else ""})
    rows = []
    for idx, row in t.iterrows():
        cells = []
        for c, v in zip(t.columns, row.values, strict=True):
            if c == "rank" and idx in bands:
                lo, hi = bands[idx]
                cells.append({**_cell(v), "text": f"{lo}" if lo == hi else f"{lo}–{hi}",
                              "title": f"rank {v}; band {lo}–{hi} over the paired bootstrap"})
                continue
            if (idx, c) in fixed:  # a value by definition (the baseline's own mCE): no interval
                cells.append({**_cell(v), "text": fixed[(idx, c)], "title": "by definition"})
                continue
            cell = _cell(v, flags.get((idx, col_label(c)), ""), best.get((idx, c), ""), intervals.get((idx, c)),
                         vs.get((idx, c), ""), (idx, c) in t.attrs.get("stale", ()), lower.get((idx, col_label(c)), ""))
            if (idx, c) in t.attrs.get("cell_marks", {}):  # a verdict on the cell (the paper's claims)
                cell["ci"] = f"{cell.get('ci', '')} {t.attrs['cell_marks'][(idx, c)]}".strip()
            if cell.get("versus"):
                cell["versus_title"] = (f"{'worse' if vs[(idx, c)] == '+' else 'better'} than {vs_model}: "
                                        "the paired 95 % interval of the difference excludes 0")
            cells.append(cell)
        rows.append({"name": str(idx), "cells": cells})
    return {"css": css, "columns": columns, "rows": rows}


def _flags(cards: pd.DataFrame) -> dict:
    """(row, leaderboard column) -> the failed checks of that card."""
    out = {}
    part = cards[cards["flags"].fillna("") != ""].copy()
    if part.empty:
        return out
    part["row"] = row_label(part)
    for _, r in part.iterrows():
        col = f"{r['perturbation']}@{r['level']:g}" if pd.notna(r["level"]) else str(r["perturbation"])
        out[(r["row"], col)] = f"{col}: failed {r['flags']}"
    return out


META = (("paper", "paper"), ("venue", "venue"), ("architecture", "architecture"), ("training data", "training_data"))


def _model_facts(g: pd.DataFrame) -> dict:
    """What the cards say of the model (paper, venue, architecture, training data): the page reads cards only
    (cards written before cards carried it say nothing)."""
    return {label: ", ".join(sorted(set(g[f"model_{key}"].dropna().astype(str))))
            for label, key in META if f"model_{key}" in g and g[f"model_{key}"].notna().any()}


def _provenance(cards: pd.DataFrame) -> list[dict]:
    cards = cards.copy()
    cards["row"] = row_label(cards)
    items = []
    for row, g in cards.groupby("row"):
        created = sorted(g["created"].dropna().astype(str))
        releases = sorted(set(g["release"].dropna().astype(str))) if "release" in g else []
        facts = {
            **_model_facts(g),
            "weights sha256": ", ".join(sorted(set(g["weights_sha256"].dropna().astype(str)))) or "none (unverified)",
            "weights": ", ".join(sorted(set(g["weights"].dropna().astype(str)))),
            **({"release": ", ".join(releases)} if releases else {}),
            "suites": ", ".join(sorted({f"{s} v{v}" for s, v in zip(g["suite"], g["suite_version"], strict=True)
                                        if pd.notna(s)})),
            "protocols": ", ".join(sorted(set(g["protocol_version"].dropna().astype(str)))),
            "rbsfm": ", ".join(sorted(set(g["rbsfm_version"].dropna().astype(str)))),
            "device": ", ".join(sorted(set(g["device"].dropna().astype(str)))),
            "measured": f"{created[0]} – {created[-1]}" if created else "?",
            "cards": str(len(g)),
        }
        items.append({"row": row, "facts": list(facts.items())})
    return items


def _published(published: dict) -> dict:
    rows = pd.DataFrame(published["rows"]).set_index("model")
    cols = [c for c in ("clean", "mu_rmse_natural", "pgd@4", "pgd@16", "mu_rmse_flip_h", "mu_rmse_flip_v",
                        "t_err_09", "t_err_10", "fps_depth", "j_per_frame_depth", "mrr_18") if c in rows]
    t = rows[cols].astype(float)
    t.attrs["labels"] = {c: label(c) for c in cols}  # human labels, never the JSON keys
    return {"note": published["note"], "sources": "; ".join(sorted(set(rows["source"]))),
            "table": table_context(t, css="sortable published", marks=False)}


def render_page(sections: list[dict], unranked: pd.DataFrame, published: dict, *, results: str, errors: list) -> str:
    from .captions import LABEL_FREE_NOTE, caption

    context_sections = []
    for sec in sections:
        t, cards = sec["tables"], sec["cards"]
        board = t["leaderboard"]
        flags = _flags(cards)
        inc = board.attrs.get("incomplete", {})
        context_sections.append({
            "dataset": sec["dataset"], "title": sec["title"], "sort_key": board.attrs.get("sort_key", ""),
            "board": table_context(board, flags),
            "missing": [name for name in ("corruptions", "pgd", "pgd_gt", "flip", "pose") if name not in t],
            "incomplete": [f"{r}: " + "; ".join(incomplete_reason(k, v) for k, v in inc[r].items()) for r in inc],
            "label_free": LABEL_FREE_NOTE if sec.get("label_free") else "", "agreement": sec.get("agreement", ""),
            # every table of leaderboard.md, in its order, with its note (report.ordered_tables: one list)
            "tables": [{"name": name, "caption": caption(name), "note": note, "table": table_context(
                           table, flags if name not in ("table9", "kitti_c_published") else {},
                           css="sortable published" if table.attrs.get("published") else "sortable")}
                       for name, note, table in sec["ordered"] if name != "leaderboard"],
            "figures": [{"caption": caption, "png": paths[0].name, "svg": paths[1].name}
                        for caption, paths in sec["figures"]],
            "provenance": _provenance(cards),
        })
    not_ranked = None
    if len(unranked):
        not_ranked = {"count": len(unranked), "names": ", ".join(sorted(set(unranked["model"].astype(str))))}
    from markupsafe import Markup

    return _environment().get_template("leaderboard.html.j2").render(
        style=Markup((TEMPLATES / "leaderboard.css").read_text()),
        script=Markup((TEMPLATES / "leaderboard.js").read_text()),
        rendered=time.strftime("%Y-%m-%d %H:%M"), results=str(results), errors=errors,
        errors_text="; ".join(f"{p}: {r}" for p, r in errors[:5]), sections=context_sections, unranked=not_ranked,
        published=_published(published),
        shared=has_partial(t for sec in sections for t in sec["tables"].values()),
        stale=has_stale(t for sec in sections for t in sec["tables"].values()),
        # the legend lists every mark, each with one meaning (the same symbols as the tables' text)
        symbols={"lower_bound": NOT_CONVERGED, "approximate": APPROXIMATE, "shared": SHARED, "stale": STALE})
