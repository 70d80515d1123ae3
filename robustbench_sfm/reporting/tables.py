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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from ..metrics.table import CLOSER_TO_ZERO, HIGHER, LOWER, METRICS, NEITHER, better
from ..suites import FLIP_EPSILONS
from .aggregates import dee2_of_means, robustness_table
from .intervals import APPROXIMATE

METRIC = "rmse"


def _one(*means):
    return means[0]


def _mean(*means):
    return sum(means) / len(means)


@dataclass(frozen=True)
class Cell:
    """Where a table cell's number comes from: f of the means of its sources,
    each a (card key, metric); its interval resamples those (evidence.py)."""

    sources: tuple
    f: Callable = _one


def row_label(df: pd.DataFrame) -> pd.Series:
    short = df["weights_sha256"].fillna("").astype(str).str[:8]
    return df["model"].astype(str) + np.where(short != "", " (" + short + ")", "")


def most_images(df: pd.DataFrame) -> pd.DataFrame:
    """One card per (row, perturbation, level): the one measured on the most images."""
    order = df.sort_values("n_images", ascending=False, kind="stable")
    return order.drop_duplicates(["row", "perturbation", "level"], keep="first").sort_index()


def card_table(df: pd.DataFrame, index, columns, metric: str) -> pd.DataFrame:
    """A pivot of one metric of cards (one card per cell), its cells' sources in attrs."""
    part = df[df[metric].notna()] if metric in df else df.iloc[0:0]
    if part.empty:
        return pd.DataFrame()
    t = part.pivot_table(index=index, columns=columns, values=metric, aggfunc="first")
    keys = part.pivot_table(index=index, columns=columns, values="key", aggfunc="first")
    cells = {}
    for r in keys.index:
        for c in keys.columns:
            k = keys.at[r, c]
            if isinstance(k, str):
                cells[(r, c)] = Cell(((k, metric),))
    t.attrs = {"metric": metric, "cells": cells}
    return t


def _set_column(t: pd.DataFrame, col, values: pd.Series, cells: dict) -> None:
    t[col] = values.reindex(t.index)
    t.attrs.setdefault("cells", {}).update({(r, col): cell for r, cell in cells.items() if r in t.index})


def _column_of(df: pd.DataFrame, name: str, metric: str, level=None, images=None) -> tuple[pd.Series, dict]:
    """One card per row of (perturbation, level): its metric and cell
    (``images``: prefer the cards on that set of images)."""
    at = df["level"].isna() if level is None else df["level"] == level
    part = df[(df["perturbation"] == name) & at]
    if metric not in part:
        return pd.Series(dtype=float), {}
    part = part[part[metric].notna()]
    if images is not None and "images" in part:
        same = part["images"].fillna("") == (images or "")
        part = pd.concat([part[same], part[~same]])
    part = part.drop_duplicates("row", keep="first")
    return part.set_index("row")[metric], {r: Cell(((k, metric),)) for r, k in zip(part["row"], part["key"],
                                                                                    strict=True)}


def tables(df: pd.DataFrame, metric: str = METRIC, baseline_model: str = "monodepth2",
           rank_by: str | None = None) -> dict[str, pd.DataFrame]:
    """The tables of one dataset / split; rows are labelled model (checkpoint).
    Each table's attrs say which metric it shows and where each cell comes
    from (`cells`), so that `attach_intervals` can give every number its interval.
    One builder per table; a table without cards to show is left out."""
    df = df.copy()
    df["row"] = row_label(df)
    full = df
    df = most_images(df)
    clean, clean_cells = _column_of(df, "clean", metric)
    built = {"corruptions": corruptions_table(df, metric, clean, clean_cells),
             **{name: pgd_table(df, full, name, metric) for name in ("pgd", "pgd_gt")},
             "flip": flip_table(df, metric), "severities": severities_table(df, metric), "pose": pose_table(df)}
    out = {name: t for name, t in built.items() if t is not None and not t.empty}
    if "corruptions" in out:
        out["drop"] = robustness_drop(out["corruptions"])
    out["worst_case"] = worst_case_table(full, metric)
    out["corruptions_3d"] = corruptions_3d_table(df, metric, clean, clean_cells)
    out["kitti_c"] = kitti_c_table(df)
    if not out["kitti_c"].empty:
        for which in (1, 3):  # RoboDepth's CE on its two other scores, beside DEE2's
            out[f"kitti_c_dee{which}"] = kitti_c_ce_table(df, which)
        out["kitti_c_published"] = kitti_c_published()
    out = {name: t for name, t in out.items() if not t.empty}
    out["leaderboard"] = leaderboard(full, df, out, baseline_model, rank_by)
    t9 = table9(out["leaderboard"])
    if t9 is not None:
        out["table9"] = t9
    return out


def corruptions_table(df: pd.DataFrame, metric: str, clean: pd.Series, clean_cells: dict) -> pd.DataFrame | None:
    """Models x the 15 corruptions at severity 5, with clean and the mean of the 15 (when all exist)."""
    corr = df[(df["kind"] == "corruption") & (df["level"] == 5.0) & df["perturbation"].isin(CORRUPTIONS)]
    if not len(corr) or metric not in corr:
        return None
    t = card_table(corr, "row", "perturbation", metric)
    if t.empty:
        return None
    cells = t.attrs["cells"]
    t = t.reindex(columns=[c for c in CORRUPTIONS if c in t.columns])
    t.attrs = {"metric": metric, "cells": cells}
    t.insert(0, "clean", clean.reindex(t.index))
    t.attrs["cells"].update({(r, "clean"): c for r, c in clean_cells.items()})
    present = [c for c in CORRUPTIONS if c in t.columns]
    complete = t[list(CORRUPTIONS)].notna().all(axis=1) if set(CORRUPTIONS) <= set(t.columns) \
        else pd.Series(False, t.index)
    t["mean-15"] = t[present].mean(axis=1).where(complete)
    for r in t.index[complete]:
        t.attrs["cells"][(r, "mean-15")] = Cell(tuple(t.attrs["cells"][(r, c)].sources[0] for c in CORRUPTIONS),
                                                _mean)
    if not t.drop(columns=["clean", "mean-15"]).notna().any().any():  # a split without depth GT has no RMSE
        return None
    return t


def pgd_table(df: pd.DataFrame, full: pd.DataFrame, name: str, metric: str) -> pd.DataFrame | None:
    """Models x eps of one attack (pgd, pgd_gt), with clean on the attacks' own images at eps 0."""
    part = df[df["perturbation"] == name]
    t = card_table(part, "row", "level", metric) if len(part) else pd.DataFrame()
    if t.empty:
        return None
    images = part["images"].dropna().iloc[0] if "images" in part and part["images"].notna().any() else ""
    zero, zero_cells = _column_of(full, "clean", metric, images=images)  # clean on the attacks' images
    t.insert(0, 0.0, zero.reindex(t.index))
    t.attrs["cells"].update({(r, 0.0): c for r, c in zero_cells.items()})
    return t


def flip_table(df: pd.DataFrame, metric: str) -> pd.DataFrame | None:
    """Models x (direction, eps) of the flip attacks, with each direction's mean over FLIP_EPSILONS."""
    flip = df[df["perturbation"].isin(["flip_h", "flip_v"])]
    if not len(flip) or metric not in flip:
        return None
    t = card_table(flip, "row", ["perturbation", "level"], metric)
    if t.empty:
        return None
    cells = t.attrs["cells"]
    for d in ("flip_h", "flip_v"):
        if d in t.columns.get_level_values(0):
            sub = t[d].reindex(columns=list(FLIP_EPSILONS))
            ok = sub.notna().all(axis=1)
            t[(d, "mean")] = sub.mean(axis=1).where(ok)
            for r in t.index[ok]:
                cells[(r, (d, "mean"))] = Cell(tuple(cells[(r, (d, e))].sources[0] for e in FLIP_EPSILONS), _mean)
    t = t.sort_index(axis=1)
    t.attrs = {"metric": metric, "cells": cells}
    return t


def severities_table(df: pd.DataFrame, metric: str) -> pd.DataFrame | None:
    """(model, corruption) x severity, where more than one severity was run."""
    sev = df[df["kind"] == "corruption"]
    if not len(sev) or sev["level"].nunique() <= 1 or metric not in sev:
        return None
    return card_table(sev, ["row", "perturbation"], "level", metric)


def pose_table(df: pd.DataFrame) -> pd.DataFrame | None:
    """Models x clean and the 15 at severity 5, in t_err (splits with trajectories)."""
    if "t_err" not in df or not df["t_err"].notna().any():
        return None
    pose = df[df["kind"].isin(["clean", "corruption"]) & df["t_err"].notna()]
    pose = pose[(pose["kind"] == "clean") | (pose["level"] == 5.0)]
    t = card_table(pose, "row", "perturbation", "t_err")
    cells = t.attrs["cells"]
    t = t.reindex(columns=[c for c in ["clean", *CORRUPTIONS] if c in t.columns])
    t.attrs = {"metric": "t_err", "cells": cells}
    return t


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


def _minus(a, b):
    return a - b


def kitti_c_table(df: pd.DataFrame) -> pd.DataFrame:
    """RoboDepth's leaderboard form: model, mCE, mRR, clean DEE2, the 18 DEE2
    (severity-averaged), from runs that have KITTI-C's extra corruptions at
    all five severities; CE / RR against RoboDepth's published Monodepth2-R18."""
    from corruptions import EXTRA_NAMES, KITTI_C_NAMES

    from .kitti_c_scores import NOT_COMPARABLE, interval_functions, kitti_c, not_comparable

    rows, cells, notes = {}, {}, {}
    fns = interval_functions()
    for r, part in df.groupby("row"):
        if not part["perturbation"].isin(EXTRA_NAMES).any():
            continue
        k = kitti_c(part)
        why = not_comparable(part)
        if why:
            notes[r] = f"{NOT_COMPARABLE}: {why}"
        row = {"mCE (RoboDepth)": k.mce, "mRR (RoboDepth)": k.mrr, "RmCE": k.rmce, "clean": k.clean}
        row.update({c: k.dee2.get(c) for c in KITTI_C_NAMES})
        rows[r] = row
        if k.clean is not None:
            cells[(r, "clean")] = Cell(tuple(k.sources[:2]), dee2_of_means)
        at = 2
        for c in KITTI_C_NAMES:
            if c in k.dee2:
                cells[(r, c)] = Cell(tuple(k.sources[at : at + 10]), dee2_of_means)
                at += 10
        if k.complete:
            cells[(r, "mCE (RoboDepth)")] = Cell(tuple(k.sources), fns["robodepth_mce"])
            cells[(r, "mRR (RoboDepth)")] = Cell(tuple(k.sources), fns["robodepth_mrr"])
            cells[(r, "RmCE")] = Cell(tuple(k.sources), fns["robodepth_rmce"])
    if not rows:
        return pd.DataFrame()
    t = pd.DataFrame.from_dict(rows, orient="index").astype(float)
    t = t.sort_values("mCE (RoboDepth)", na_position="last")
    t.attrs = {"metric": "dee2", "metrics": {"mCE (RoboDepth)": "robodepth_mce", "mRR (RoboDepth)": "robodepth_mrr",
                                              "RmCE": "robodepth_mce"}, "cells": cells, "row_notes": notes}
    return t


def kitti_c_ce_table(df: pd.DataFrame, which: int) -> pd.DataFrame:
    """RoboDepth's CE table on DEE1 or DEE3 (its per-model pages show all three): mCE / RmCE / mRR and
    the 18 CE_i (%) against the baseline's same DEE, each with its interval (unrounded, as for DEE2)."""
    from corruptions import KITTI_C_NAMES

    from .kitti_c_scores import BASELINE, dee_of_means, interval_functions, kitti_c, scores

    rows, cells, fns = {}, {}, interval_functions(which)
    dee_attr = {1: "dee1", 3: "dee3"}[which]
    for r, part in df.groupby("row"):
        k = kitti_c(part)
        if not k.complete:
            continue
        sc = scores(getattr(k, dee_attr), k.clean_dee[which - 1], which=which)
        row = {f"mCE{which}": sc["mce"], f"RmCE{which}": sc["rmce"], f"mRR{which}": sc["mrr"]}
        row.update({c: 100.0 * sc["ce"][c] for c in KITTI_C_NAMES})
        rows[r] = row
        for name, col in (("mce", f"mCE{which}"), ("rmce", f"RmCE{which}"), ("mrr", f"mRR{which}")):
            cells[(r, col)] = Cell(tuple(k.sources), fns[f"robodepth_{name}"])
        for j, c in enumerate(KITTI_C_NAMES):
            base = BASELINE[c][which - 1]
            cells[(r, c)] = Cell(tuple(k.sources[2 + 10 * j : 12 + 10 * j]),
                                 lambda *m, base=base: 100.0 * dee_of_means(*m, which=which) / base)
    if not rows:
        return pd.DataFrame()
    t = pd.DataFrame.from_dict(rows, orient="index").astype(float).sort_values(f"mCE{which}")
    t.attrs = {"metric": "robodepth_mce", "metrics": {f"mRR{which}": "robodepth_mrr"}, "cells": cells}
    return t


def kitti_c_published() -> pd.DataFrame:
    """RoboDepth's whole KITTI-C table (docs/RESULT.md; docs/PROTOCOLS.md §11.9): modality, resolution, mCE /
    mRR as listed, RmCE from its listed DEE2 (RoboDepth's arithmetic), clean and the 18 DEE2; sorted by mCE,
    as RoboDepth ranks; reported, not reproduced, never ranked with measured rows."""
    from corruptions import KITTI_C_NAMES

    from .kitti_c_scores import scores
    from .published import load_published

    published = load_published()
    rows = {}
    for r in published.get("robodepth_kitti_c", []):
        d = r.get("dee2", {})
        rmce = scores(d, d["clean"])["rmce"] if set(KITTI_C_NAMES) <= set(d) and "clean" in d else None
        rows[r["model"]] = {"modality": r.get("modality"), "resolution": r.get("resolution"),
                            "mCE (RoboDepth)": r["mce"], "mRR (RoboDepth)": r["mrr"], "RmCE (from its DEE2)": rmce,
                            **d}
    t = pd.DataFrame.from_dict(rows, orient="index").sort_values("mCE (RoboDepth)")
    t.attrs = {"metric": "dee2", "metrics": {"mCE (RoboDepth)": "robodepth_mce", "mRR (RoboDepth)": "robodepth_mrr",
                                             "RmCE (from its DEE2)": "robodepth_mce"},
               "published": True, "cells": {}, "row_notes": published.get("robodepth_kitti_c_notes", {})}
    return t


def worst_case_table(df: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Per model and eps: the paper's pgd, pgd_gt and the worst-case ensemble
    side by side, and the gap (worst case - pgd_gt, paired over the same images)."""
    names = [n for n in ("worst_case", "worst_case_fast") if (df["perturbation"] == n).any()]
    if not names or metric not in df:
        return pd.DataFrame()
    wc = df[df["perturbation"] == names[0]]
    label = WORST_CASE_LABEL[names[0]]
    images = wc["images"].dropna().iloc[0] if "images" in wc and wc["images"].notna().any() else ""
    t = pd.DataFrame(index=sorted(set(wc["row"])))
    t.attrs["cells"] = {}
    for eps in sorted(set(wc["level"].dropna())):
        cols = {}
        for name, head in (("pgd", "pgd"), ("pgd_gt", "pgd_gt"), (names[0], "worst case")):
            values, cells = _column_of(df, name, metric, level=eps, images=images)
            if len(values):
                _set_column(t, f"{label if head == 'worst case' else head}@{eps:g}", values, cells)
                cols[head] = cells
        for r, cell in cols.get("worst case", {}).items():  # the evidence that the number is not yet a bound
            rows = wc[wc["key"] == cell.sources[0][0]]
            still = rows["images_still_improving"].iloc[0] if "images_still_improving" in rows and len(rows) else None
            if pd.notna(still) and still > 0:
                t.attrs.setdefault("lower_bounds", {})[(r, f"{label}@{eps:g}")] = (
                    f"lower bound, not converged: on {int(still)} of {int(rows['n_images'].iloc[0])} images the "
                    "winning attack's loss was still rising over its last 20 % of iterations")
        if "worst case" in cols and "pgd_gt" in cols:
            gap = t[f"{label}@{eps:g}"] - t[f"pgd_gt@{eps:g}"]
            cells = {r: Cell((cols["worst case"][r].sources[0], cols["pgd_gt"][r].sources[0]), _minus)
                     for r in t.index if r in cols["worst case"] and r in cols["pgd_gt"]}
            _set_column(t, f"gap@{eps:g}", gap, cells)
    cells, lower = t.attrs["cells"], t.attrs.get("lower_bounds", {})
    t = t.dropna(axis=1, how="all")
    t.attrs = {"metric": metric, "cells": {k: v for k, v in cells.items() if k[1] in t.columns}, "label": label,
               "lower_bounds": lower}
    return t


#: the worst-case columns say what they use (GT labels) and which budget ran; a fast one is a lower bound
WORST_CASE_LABEL = {"worst_case": "worst case (label-based, standard)",
                    "worst_case_fast": "worst case (label-based, fast: a lower bound)"}
NOT_CONVERGED = "↑"  # a worst case whose winning attack was still improving: a lower bound


def corruptions_3d_table(df: pd.DataFrame, metric: str, clean: pd.Series, clean_cells: dict) -> pd.DataFrame:
    """Each depth-aware corruption beside its 2D counterpart (severity 5), and their difference."""
    from corruptions.depth_aware import COUNTERPART, DEPTH_NAMES

    part = df[df["perturbation"].isin(DEPTH_NAMES) & (df["level"] == 5.0)]
    if part.empty or metric not in part:
        return pd.DataFrame()
    names = [n for d in DEPTH_NAMES for n in (COUNTERPART[d], d)]
    part = df[df["perturbation"].isin(names) & (df["level"] == 5.0)]
    t = card_table(part, "row", "perturbation", metric)
    if t.empty:
        return t
    cells = t.attrs["cells"]
    t = t.reindex(columns=[c for c in dict.fromkeys(names) if c in t.columns])
    t.attrs = {"metric": metric, "cells": cells}
    _set_column(t, "clean", clean, clean_cells)
    return t[["clean", *[c for c in t.columns if c != "clean"]]].pipe(lambda x: x.__finalize__(t))


def robustness_drop(corruptions: pd.DataFrame) -> pd.DataFrame:
    """Per model and corruption: RMSE under the corruption minus clean RMSE,
    a paired difference over the same images (its cell: both cards)."""
    cols = [c for c in corruptions.columns if c not in ("clean", "mean-15")]
    t = corruptions[cols].sub(corruptions["clean"], axis=0)
    cells = {}
    src = corruptions.attrs.get("cells", {})
    for r in t.index:
        for c in cols:
            if (r, c) in src and (r, "clean") in src:
                cells[(r, c)] = Cell((src[(r, c)].sources[0], src[(r, "clean")].sources[0]), _minus)
    t.attrs = {"metric": corruptions.attrs.get("metric", METRIC), "cells": cells, "difference": True}
    return t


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
    _set_column(board, col, agg[name], cells)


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
                    _set_column(board, f"{name}@{eps:g}", t[name][eps], cells)


def _pose_and_efficiency_columns(board: pd.DataFrame, df: pd.DataFrame, agg: pd.DataFrame) -> None:
    """Pose (clean t_err, t_err under corruption), intrinsics, speed, energy, size and flagged cards."""
    if "t_err" in df:
        values, cells = _column_of(df, "clean", "t_err")
        _set_column(board, "t_err clean", values, cells)
        _aggregate_column(board, agg, "t_err natural", "t_err_natural")
    if "fx_abs_err" in df:
        values, cells = _column_of(df, "clean", "fx_abs_err")
        _set_column(board, "|fx| err % clean", values, cells)
    eff = df[df["kind"] == "efficiency"]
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
                rank_by: str | None = None) -> pd.DataFrame:
    """One row per model run: clean, the aggregates, the adversarial and pose columns, efficiency; ranked
    (`rank_by`, or µRMSE natural) with the rank bands attach_intervals computes for that column."""
    agg = robustness_table(full, baseline_model, with_aggregates=True)
    agg["row"] = row_label(agg)
    agg = agg.set_index("row")
    board = pd.DataFrame(index=sorted(set(df["row"])))
    board.attrs["cells"] = {}
    for col, metric in (("clean RMSE", "rmse"), ("clean abs rel", "abs_rel"), ("clean a1", "a1")):
        if metric in df:
            values, cells = _column_of(df, "clean", metric)
            _set_column(board, col, values, cells)
    for col, name in (("µRMSE natural", "mu_rmse_natural"), ("mCE-15", "mce_15"), ("mRR-15", "mrr_15")):
        _aggregate_column(board, agg, col, name)
    _copied_columns(board, t)
    for col, name in (("µRMSE flip H", "mu_rmse_flip_h"), ("µRMSE flip V", "mu_rmse_flip_v")):
        _aggregate_column(board, agg, col, name)
    _pose_and_efficiency_columns(board, df, agg)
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


def attach_intervals(t: pd.DataFrame, evidence) -> pd.DataFrame:
    """Every cell's interval (attrs 'intervals': (row, column) -> Interval),
    computed from its sources; for the leaderboard, rank bands from the
    bootstrap of its ranking column (attrs 'rank_bands')."""
    cells = t.attrs.get("cells", {})
    evidence.precompute([s for c in cells.values() if c.f is _one for s in c.sources])
    out = {}
    for (r, col), cell in cells.items():
        if col not in t.columns or r not in t.index or not np.isfinite(t.at[r, col]):
            continue
        if cell.f is _one and len(cell.sources) == 1:
            out[(r, col)] = evidence.metric(*cell.sources[0])  # its estimate: the card's own value
        elif cell.f is _minus and len(cell.sources) == 2 and cell.sources[0][1] == cell.sources[1][1]:
            # a paired difference (a drop, a gap): the mean over the images both cards scored
            (ka, m), (kb, _) = cell.sources
            out[(r, col)] = d = evidence.difference(ka, kb, m)
            if np.isfinite(d.estimate):
                t.at[r, col] = d.estimate
        else:
            out[(r, col)] = evidence.combine(list(cell.sources), cell.f, float(t.at[r, col]))
    t.attrs["intervals"] = out
    key = t.attrs.get("rank_column")
    if key and key in t.columns:
        t.attrs["rank_bands"] = rank_band_of(t, key, evidence)
    return t


def versus(t: pd.DataFrame, baseline_model: str, evidence) -> dict:
    """(row, column) -> '+' / '-' where a model's number is resolved to be
    worse / better than the baseline model's in the same column (the paired
    difference of their cards on the same images excludes 0); attrs 'versus'."""
    cells = t.attrs.get("cells", {})
    base_rows = [r for r in t.index if str(r).split(" (")[0] == baseline_model]
    out = {}
    if len(base_rows) != 1:
        return out
    base = base_rows[0]
    direction = better(t.attrs.get("metric"))
    for (r, c), cell in cells.items():
        if r == base or (base, c) not in cells or len(cell.sources) != 1 or len(cells[(base, c)].sources) != 1:
            continue
        (ka, m), (kb, _) = cell.sources[0], cells[(base, c)].sources[0]
        d = evidence.difference(ka, kb, m)
        if d.resolved(0.0) and direction in (LOWER, HIGHER):  # never on fewer than 30 images
            worse = d.estimate > 0 if direction == LOWER else d.estimate < 0
            out[(r, c)] = "+" if worse else "-"
    t.attrs["versus"] = out
    t.attrs["versus_model"] = base
    return out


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


NO_INTERVAL = "†"  # marks a measured number without an interval (its legend says why)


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
    if (row, col) in t.attrs.get("lower_bounds", {}):
        text += NOT_CONVERGED
    iv = interval_of(t, row, col)
    if iv is None or text == "–":
        return text
    if not iv.available:
        return text + NO_INTERVAL
    return f"{text} {APPROXIMATE if iv.approximate else ''}[{iv.lo:.3f}, {iv.hi:.3f}]"


def markdown(t: pd.DataFrame) -> str:
    lines = ["| model | " + " | ".join(md_escape(col_label(c)) for c in t.columns) + " |",
             "|---" * (len(t.columns) + 1) + "|"]
    for idx, row in t.iterrows():
        cells = [md_escape(cell_text(t, idx, c, v)) for c, v in zip(t.columns, row.values, strict=True)]
        lines.append(f"| {md_escape(col_label(idx))} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def why_no_interval(t: pd.DataFrame) -> list[str]:
    """The reasons some of the table's numbers have no interval (for the legend)."""
    return sorted({iv.why for iv in t.attrs.get("intervals", {}).values() if not iv.available and iv.why})


def row_caveats(t: pd.DataFrame) -> str:
    """The table's per-row caveats in one line (e.g. a RoboDepth score not comparable with RoboDepth's table)."""
    notes = t.attrs.get("row_notes", {})
    return "; ".join(f"{r}: {n}" for r, n in notes.items())


def with_interval_columns(t: pd.DataFrame) -> pd.DataFrame:
    """The table for CSV: each column with intervals followed by `<column>_lo` and `<column>_hi`
    (and a `note` column where rows carry caveats)."""
    flat = pd.DataFrame(index=t.index)
    for c in t.columns:
        name = col_label(c)
        flat[name] = [cell_text(t, r, c, v) if c == "rank" else v for r, v in t[c].items()]
        ivs = [interval_of(t, r, c) for r in t.index]
        if any(iv is not None for iv in ivs):
            flat[f"{name}_lo"] = [iv.lo if iv is not None else None for iv in ivs]
            flat[f"{name}_hi"] = [iv.hi if iv is not None else None for iv in ivs]
            if any(iv is not None and iv.approximate for iv in ivs):  # fewer than 30 images
                flat[f"{name}_approximate"] = [bool(iv is not None and iv.approximate) for iv in ivs]
    if t.attrs.get("row_notes"):
        flat["note"] = [t.attrs["row_notes"].get(r, "") for r in t.index]
    return flat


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
             "model & " + " & ".join(latex_escape(col_label(c)) for c in cols) + r" \\", r"\midrule"]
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
