"""The tables of one dataset / split, from its cards, and their text formats.

- `tables()`: the leaderboard (clean metrics, µRMSE natural, mCE-15 /
  mRR-15, PGD, pgd_gt, flips, t_err clean / under corruption, K error, fps,
  J/frame, parameters, attack-effect flags), the corruption table (clean + the
  15 at severity 5), PGD, pgd_gt and flip tables (RMSE by eps), severities,
  pose (t_err per corruption), and the paper's Table 9 form;
- each as Markdown (escaped), CSV and LaTeX (booktabs, best bold, second
  underlined: the direction comes from the metric table, metrics/table.py).
Aggregates come from aggregates.py; an incomplete one is shown as such.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from ..metrics.table import CLOSER_TO_ZERO, HIGHER, NEITHER, better
from ..suites import FLIP_EPSILONS
from .aggregates import robustness_table

METRIC = "rmse"


def row_label(df: pd.DataFrame) -> pd.Series:
    short = df["checkpoint_sha256"].fillna("").astype(str).str[:8]
    return df["model"].astype(str) + np.where(short != "", " (" + short + ")", "")


def _pivot(df: pd.DataFrame, name: str, metric: str = METRIC) -> pd.DataFrame | None:
    part = df[df["perturbation"] == name]
    if part.empty or metric not in part:
        return None
    return part.pivot_table(index="row", columns="level", values=metric, aggfunc="mean")


def tables(df: pd.DataFrame, metric: str = METRIC, baseline_model: str = "monodepth2") -> dict[str, pd.DataFrame]:
    """The tables of one dataset / split; rows are labelled model (checkpoint)."""
    df = df.copy()
    df["row"] = row_label(df)
    out: dict[str, pd.DataFrame] = {}
    clean = df[df["perturbation"] == "clean"].groupby("row")[metric].mean() if metric in df else pd.Series(dtype=float)
    corr = df[(df["kind"] == "corruption") & (df["level"] == 5.0)]
    if len(corr) and metric in corr:
        t = corr.pivot_table(index="row", columns="perturbation", values=metric, aggfunc="mean")
        t = t.reindex(columns=[c for c in CORRUPTIONS if c in t.columns])
        t.insert(0, "clean", clean.reindex(t.index))
        complete = t[list(CORRUPTIONS)].notna().all(axis=1) if set(CORRUPTIONS) <= set(t.columns) else pd.Series(False, t.index)
        t["mean-15"] = t[[c for c in CORRUPTIONS if c in t.columns]].mean(axis=1).where(complete)
        if t.drop(columns=["clean", "mean-15"]).notna().any().any():  # a split without depth GT has no RMSE
            out["corruptions"] = t
    for name in ("pgd", "pgd_gt"):
        t = _pivot(df, name, metric)
        if t is not None:
            t.insert(0, 0.0, clean.reindex(t.index))
            out[name] = t
    flip = df[df["perturbation"].isin(["flip_h", "flip_v"])]
    if len(flip) and metric in flip:
        t = flip.pivot_table(index="row", columns=["perturbation", "level"], values=metric, aggfunc="mean")
        for d in ("flip_h", "flip_v"):
            if d in t.columns.get_level_values(0):
                sub = t[d].reindex(columns=list(FLIP_EPSILONS))
                t[(d, "mean")] = sub.mean(axis=1).where(sub.notna().all(axis=1))
        out["flip"] = t.sort_index(axis=1)
    sev = df[df["kind"] == "corruption"]
    if len(sev) and sev["level"].nunique() > 1 and metric in sev:
        out["severities"] = sev.pivot_table(index=["row", "perturbation"], columns="level", values=metric,
                                            aggfunc="mean")
    if "t_err" in df and df["t_err"].notna().any():
        pose = df[df["kind"].isin(["clean", "corruption"]) & df["t_err"].notna()]
        pose = pose[(pose["kind"] == "clean") | (pose["level"] == 5.0)]
        t = pose.pivot_table(index="row", columns="perturbation", values="t_err", aggfunc="mean")
        out["pose"] = t.reindex(columns=[c for c in ["clean", *CORRUPTIONS] if c in t.columns])
    for name, t in out.items():
        t.attrs["metric"] = "t_err" if name == "pose" else metric
    out["leaderboard"] = leaderboard(df, out, clean, baseline_model)
    table9 = out["leaderboard"][[c for c in ("µRMSE natural", "µRMSE flip H", "µRMSE flip V", "mCE-15", "mRR-15")
                                 if c in out["leaderboard"]]].copy()
    if table9.shape[1]:
        table9.attrs = {"metrics": {c: LEADERBOARD_METRICS[c] for c in table9.columns}}
        out["table9"] = table9
    return out


def leaderboard(df: pd.DataFrame, t: dict, clean: pd.Series, baseline_model: str) -> pd.DataFrame:
    agg = robustness_table(df, baseline_model)
    agg["row"] = row_label(agg)
    agg = agg.set_index("row")
    board = pd.DataFrame(index=sorted(set(df["row"])))
    for col, metric in (("clean RMSE", "rmse"), ("clean abs rel", "abs_rel"), ("clean a1", "a1")):
        if metric in df:
            board[col] = df[df["perturbation"] == "clean"].groupby("row")[metric].mean()
    board["µRMSE natural"] = agg["mu_rmse_natural"]
    board["mCE-15"] = agg["mce_15"]
    board["mRR-15"] = agg["mrr_15"]
    for name in ("pgd", "pgd_gt"):
        if name in t:
            for eps in (4.0, 16.0):
                if eps in t[name].columns:
                    board[f"{name}@{eps:g}"] = t[name][eps]
    board["µRMSE flip H"] = agg["mu_rmse_flip_h"]
    board["µRMSE flip V"] = agg["mu_rmse_flip_v"]
    if "t_err" in df:
        board["t_err clean"] = df[df["perturbation"] == "clean"].groupby("row")["t_err"].mean()
        board["t_err natural"] = agg["t_err_natural"]
    if "fx_abs_err" in df:
        board["|fx| err % clean"] = df[df["perturbation"] == "clean"].groupby("row")["fx_abs_err"].mean()
    eff = df[df["kind"] == "efficiency"]
    for col, metric in (("fps depth", "fps_depth_b1"), ("J/frame depth", "j_per_frame_depth")):
        if metric in eff:
            board[col] = eff.groupby("row")[metric].mean()
    if {"params_depth", "params_pose"} <= set(eff.columns):
        board["params (M)"] = eff.groupby("row")[["params_depth", "params_pose"]].mean().sum(axis=1, min_count=1) / 1e6
    flagged = df[df["flags"].fillna("") != ""].groupby("row")["flags"].count()
    board["flagged cards"] = flagged.reindex(board.index).fillna(0).astype(int)
    board = board.dropna(axis=1, how="all")
    board.attrs["metrics"] = {c: m for c, m in LEADERBOARD_METRICS.items() if c in board}
    # rank by depth robustness, else clean depth, else (pose-only splits) pose robustness
    key = next((k for k in ("µRMSE natural", "clean RMSE", "t_err natural", "t_err clean")
                if k in board and board[k].notna().any()), "clean RMSE")
    board = board.sort_values(key, na_position="last") if key in board else board
    ranked = board[key].notna() if key in board else pd.Series(False, board.index)
    board.insert(0, "rank", [str(i) for i in range(1, int(ranked.sum()) + 1)] + ["–"] * int((~ranked).sum()))
    board.attrs["sort_key"] = key
    board.attrs["incomplete"] = {r: v for r, v in agg["incomplete"].items() if v} if "incomplete" in agg else {}
    return board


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


def md_escape(s) -> str:
    return str(s).replace("\\", "\\\\").replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;") \
        .replace("*", "\\*").replace("_", "\\_").replace("`", "\\`")


def markdown(t: pd.DataFrame) -> str:
    lines = ["| model | " + " | ".join(md_escape(col_label(c)) for c in t.columns) + " |", "|---" * (len(t.columns) + 1) + "|"]
    for idx, row in t.iterrows():
        lines.append(f"| {md_escape(col_label(idx))} | " + " | ".join(md_escape(_fmt(v)) for v in row.values) + " |")
    return "\n".join(lines)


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
    """booktabs; per numeric column the best value bold, the second underlined."""
    cols = list(t.columns)
    marks = {k: {"best": "textbf", "second": "underline"}[v] for k, v in best_marks(t).items()}
    lines = [r"\begin{tabular}{l" + "r" * len(cols) + "}", r"\toprule",
             "model & " + " & ".join(latex_escape(col_label(c)) for c in cols) + r" \\", r"\midrule"]
    for idx, row in t.iterrows():
        cells = []
        for c, v in zip(cols, row.values, strict=True):
            s = latex_escape(_fmt(v))
            cells.append(f"\\{marks[(idx, c)]}{{{s}}}" if (idx, c) in marks else s)
        lines.append(latex_escape(col_label(idx)) + " & " + " & ".join(cells) + r" \\")
    return "\n".join(lines + [r"\bottomrule", r"\end{tabular}"]) + "\n"

#: the metric each leaderboard column shows (for its best value and its title)
LEADERBOARD_METRICS = {
    "clean RMSE": "rmse", "clean abs rel": "abs_rel", "clean a1": "a1", "µRMSE natural": "mu_rmse_natural",
    "mCE-15": "mce_15", "mRR-15": "mrr_15", "pgd@4": "rmse", "pgd@16": "rmse", "pgd_gt@4": "rmse",
    "pgd_gt@16": "rmse", "µRMSE flip H": "mu_rmse_flip_h", "µRMSE flip V": "mu_rmse_flip_v", "t_err clean": "t_err",
    "t_err natural": "t_err_natural", "|fx| err % clean": "fx_abs_err", "fps depth": "fps_depth_b1",
    "J/frame depth": "j_per_frame_depth", "params (M)": "params_depth",
}
