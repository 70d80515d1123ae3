"""The leaderboard of one dataset / split: one row per model run (clean, the aggregates, the adversarial and
pose columns, efficiency), ranked by µRMSE natural or `report --rank-by`, with rank bands over the paired
bootstrap; and the paper's Table 9 form of it."""
from __future__ import annotations

import numpy as np
import pandas as pd

from ..metrics.table import HIGHER, METRICS, better
from ..vocabulary import Kind
from .aggregates import robustness_table
from .table_cells import Cell, column_of, row_label, set_column
from .table_formats import WORST_CASE_LABEL

#: the metric each leaderboard column shows (for its best value and its title)
LEADERBOARD_METRICS = {
    "clean RMSE": "rmse", "clean abs rel": "abs_rel", "clean a1": "a1",
    # an aggregate's column is named by its label in the metric table (µRMSE natural, mCE-15, ...)
    **{m.label: m.name for m in METRICS.values() if m.aggregate},
    **{f"{label}@{eps}": "rmse" for label in WORST_CASE_LABEL.values() for eps in (4, 16)},
    "pgd@4": "rmse", "pgd@16": "rmse", "pgd_gt@4": "rmse", "pgd_gt@16": "rmse", "t_err clean": "t_err",
    "|fx| err % clean": "fx_abs_err", "fps depth": "fps_depth_b1", "J/frame depth": "j_per_frame_depth",
    "params (M)": "params_depth",
}


#: what `report --rank-by` takes besides a leaderboard column's label or metric name
RANK_ALIASES = {"worst_case": "the worst case at eps 16 (whichever budget the cards name)"}


DEFAULT_RANKING = ("µRMSE natural", "clean RMSE", "t_err natural", "t_err clean")


def check_rank_by(name: str) -> None:
    """InputError unless ``name`` can rank a leaderboard (a column label, its metric, or an alias)."""
    from ..errors import unknown_name

    valid = set(LEADERBOARD_METRICS) | {m for m in LEADERBOARD_METRICS.values() if m not in ("rmse", "abs_rel", "a1")}
    if name not in valid | set(RANK_ALIASES):
        raise unknown_name("--rank-by value", name, valid | set(RANK_ALIASES))


def rank_column(board: pd.DataFrame, rank_by: str) -> str | None:
    """The board column ``rank_by`` names (None when this board has none)."""
    if rank_by in board.columns:
        return rank_by
    if rank_by == "worst_case":
        hits = [c for c in board.columns if str(c).startswith("worst case") and str(c).endswith("@16")]
    else:
        hits = [c for c in board.columns if LEADERBOARD_METRICS.get(c) == rank_by]
    return hits[0] if len(hits) == 1 and board[hits[0]].notna().any() else None


def _aggregate_column(board: pd.DataFrame, agg: pd.DataFrame, col: str, name: str) -> None:
    """A leaderboard column of one aggregate (reporting/aggregates.py), each cell with its sources."""
    if name not in agg:
        return
    cells = {}
    for r, aggs in agg["aggregates"].items():
        a = aggs.get(name)
        if a is not None and a.value is not None and a.sources:
            cells[r] = Cell(tuple(a.sources), a.f)
    set_column(board, col, agg[name], cells)


def _copied_columns(board: pd.DataFrame, t: dict) -> None:
    """Columns taken from the other tables: RoboDepth's mCE / mRR, the worst case (the adversarial column:
    the best known attack, RobustBench's rule; with its lower-bound marks) and the paper's PGD at eps 4 / 16."""
    if "kitti_c" in t:  # RoboDepth's own scores: a leaderboard can be ranked by them, as RoboDepth's is
        kc = t["kitti_c"]
        for col in ("mCE (RoboDepth)", "mRR (RoboDepth)"):
            board[col] = kc[col].reindex(board.index)
            board.attrs["cells"].update({(r, c): cell for (r, c), cell in kc.attrs["cells"].items()
                                         if c == col and r in board.index})
    if "worst_case" in t:
        wc = t["worst_case"]
        label = wc.attrs.get("label", WORST_CASE_LABEL["worst_case"])  # names the budget
        for eps in (4.0, 16.0):
            col = f"{label}@{eps:g}"
            if col in wc.columns:
                board[col] = wc[col].reindex(board.index)
                board.attrs["cells"].update({(r, c): cell for (r, c), cell in wc.attrs["cells"].items()
                                             if c == col and r in board.index})
                board.attrs.setdefault("lower_bounds", {}).update({
                    (r, c): why for (r, c), why in wc.attrs["lower_bounds"].items() if c == col and r in board.index})
    for name in ("pgd", "pgd_gt"):
        if name in t:
            for eps in (4.0, 16.0):
                if eps in t[name].columns:
                    cells = {r: c for (r, e), c in t[name].attrs["cells"].items() if e == eps}
                    set_column(board, f"{name}@{eps:g}", t[name][eps], cells)


def _pose_and_efficiency_columns(board: pd.DataFrame, df: pd.DataFrame, agg: pd.DataFrame,
                                 label_free: bool = False) -> None:
    """Pose (clean t_err, t_err under corruption), intrinsics, speed, energy, size and flagged cards."""
    if "t_err" in df:
        if not label_free:
            values, cells = column_of(df, "clean", "t_err")
            set_column(board, "t_err clean", values, cells)
        _aggregate_column(board, agg, "t_err natural", "t_err_natural")
    if "fx_abs_err" in df and not label_free:
        values, cells = column_of(df, "clean", "fx_abs_err")
        set_column(board, "|fx| err % clean", values, cells)
    eff = df[df["kind"] == Kind.EFFICIENCY]
    for col, metric in (("fps depth", "fps_depth_b1"), ("J/frame depth", "j_per_frame_depth")):
        if metric in eff:
            board[col] = eff.groupby("row")[metric].mean()
    if {"params_depth", "params_pose"} <= set(eff.columns):
        board["params (M)"] = eff.groupby("row")[["params_depth", "params_pose"]].mean().sum(axis=1, min_count=1) / 1e6
    flagged = df[df["flags"].fillna("") != ""].groupby("row")["flags"].count()
    board["flagged cards"] = flagged.reindex(board.index).fillna(0).astype(int)


def _ranked(board: pd.DataFrame, rank_by: str | None) -> tuple[pd.DataFrame, str, str]:
    """The board sorted by its ranking column with a rank column in front; (board, column, note): by depth
    robustness, else clean depth, else (pose-only splits) pose robustness, or `rank_by` where it is measured."""
    key = next((k for k in DEFAULT_RANKING if k in board and board[k].notna().any()), "clean RMSE")
    asked = rank_column(board, rank_by) if rank_by else None
    note = f"{rank_by} is not measured here" if rank_by and asked is None else ""
    key = asked or key
    attrs = board.attrs
    descending = better(LEADERBOARD_METRICS.get(key)) == HIGHER  # mRR: higher is better
    board = board.sort_values(key, ascending=not descending, na_position="last") if key in board else board
    board.attrs = attrs
    ranked = board[key].notna() if key in board else pd.Series(False, board.index)
    board.insert(0, "rank", [str(i) for i in range(1, int(ranked.sum()) + 1)] + ["–"] * int((~ranked).sum()))
    return board, key, note


def leaderboard(full: pd.DataFrame, df: pd.DataFrame, t: dict, baseline_model: str,
                rank_by: str | None = None, label_free: bool = False) -> pd.DataFrame:
    """One row per model run: clean, the aggregates, the adversarial and pose columns, efficiency; ranked
    (`rank_by`, or µRMSE natural) with the rank bands attach_intervals computes for that column.
    ``label_free``: without the clean columns (a clean prediction against itself: 0)."""
    agg = robustness_table(full, baseline_model, with_aggregates=True)
    agg["row"] = row_label(agg)
    agg = agg.set_index("row")
    board = pd.DataFrame(index=sorted(set(df["row"])))
    board.attrs["cells"] = {}
    for col, metric in (("clean RMSE", "rmse"), ("clean abs rel", "abs_rel"), ("clean a1", "a1")):
        if metric in df and not label_free:
            values, cells = column_of(df, "clean", metric)
            set_column(board, col, values, cells)
    for col, name in (("µRMSE natural", "mu_rmse_natural"), ("mCE-15", "mce_15"), ("mRR-15", "mrr_15")):
        _aggregate_column(board, agg, col, name)
    _copied_columns(board, t)
    for col, name in (("µRMSE flip H", "mu_rmse_flip_h"), ("µRMSE flip V", "mu_rmse_flip_v")):
        _aggregate_column(board, agg, col, name)
    _pose_and_efficiency_columns(board, df, agg, label_free)
    cells, lower = board.attrs["cells"], board.attrs.get("lower_bounds", {})
    board = board.dropna(axis=1, how="all")
    board.attrs = {"metrics": {c: m for c, m in LEADERBOARD_METRICS.items() if c in board},
                   "cells": {k: v for k, v in cells.items() if k[1] in board.columns},
                   "lower_bounds": {k: v for k, v in lower.items() if k[1] in board.columns}}
    board, key, note = _ranked(board, rank_by)
    board.attrs["sort_key"] = key + (f" ({note})" if note else "")
    board.attrs["rank_column"] = key
    board.attrs["incomplete"] = {r: v for r, v in agg["incomplete"].items() if v} if "incomplete" in agg else {}
    if "mCE-15" in board:  # the baseline against itself is 100 by definition: said so, not given an interval
        model_of = dict(zip(df["row"], df["model"], strict=False))
        board.attrs["fixed_text"] = {(r, "mCE-15"): "100 (baseline)" for r in board.index
                                     if model_of.get(r) == baseline_model and board.loc[r, "mCE-15"] == 100.0}
    return board


def table9(board: pd.DataFrame) -> pd.DataFrame | None:
    """The paper's Table 9 form: the leaderboard's aggregate columns."""
    cols = [c for c in ("µRMSE natural", "µRMSE flip H", "µRMSE flip V", "mCE-15", "mRR-15") if c in board]
    if not cols:
        return None
    t = board[cols].copy()
    t.attrs = {"metrics": {c: LEADERBOARD_METRICS[c] for c in cols},
               "cells": {k: v for k, v in board.attrs.get("cells", {}).items() if k[1] in cols},
               "fixed_text": dict(board.attrs.get("fixed_text", {}))}
    return t


def rank_band_of(board: pd.DataFrame, key: str, evidence) -> dict:
    """row -> (best, worst) rank over the paired bootstrap of the ranking column;
    empty when its cells cannot be resampled together (other images, no per-unit values)."""
    from .intervals import rank_bands

    cells = board.attrs.get("cells", {})
    rows = [r for r in board.index if (r, key) in cells and pd.notna(board.at[r, key])]
    reps = []
    for r in rows:
        cell = cells[(r, key)]
        _, rep = evidence.combine(list(cell.sources), cell.f, float(board.at[r, key]), replicates=True)
        if rep is None:
            return {}
        reps.append(rep)
    if len(rows) < 2 or len({len(x) for x in reps}) != 1:
        return {}
    units = {evidence.unit_key(cells[(r, key)].sources[0]) for r in rows}
    if len(units) != 1:
        return {}
    better_is_lower = better(LEADERBOARD_METRICS.get(key)) != HIGHER
    bands = rank_bands(np.stack(reps, axis=1), lower_is_better=better_is_lower)
    return dict(zip(rows, bands, strict=True))
