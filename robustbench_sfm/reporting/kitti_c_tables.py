"""RoboDepth's tables: a measured run's KITTI-C scores (kitti_c_scores.py) in RoboDepth's form, its CE on DEE1 /
DEE3, and RoboDepth's own published rows (reported, never ranked with measured ones)."""
from __future__ import annotations

import pandas as pd

from .dee import dee_of_means
from .table_cells import Cell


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
            cells[(r, "clean")] = Cell(tuple(k.sources[:2]), dee_of_means)
        at = 2
        for c in KITTI_C_NAMES:
            if c in k.dee2:
                cells[(r, c)] = Cell(tuple(k.sources[at : at + 10]), dee_of_means)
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

    from .kitti_c_scores import BASELINE, interval_functions, kitti_c, scores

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


def kitti_c_published(reproduced: dict | None = None) -> pd.DataFrame:
    """RoboDepth's whole KITTI-C table (docs/RESULT.md; docs/PROTOCOLS.md §11.9): modality, resolution, mCE /
    mRR as listed, RmCE from its listed DEE2 (RoboDepth's arithmetic), clean and the 18 DEE2; sorted by mCE,
    as RoboDepth ranks; reported, not reproduced, never ranked with measured rows. ``reproduced``: row name ->
    the rows of this report measured with the release that reproduces it (marked in a column of its own)."""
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
    for name, by in (reproduced or {}).items():
        if name in rows:
            rows[name] = {"reproduced here by": ", ".join(sorted(by)), **rows[name]}
    t = pd.DataFrame.from_dict(rows, orient="index").sort_values("mCE (RoboDepth)")
    t.attrs = {"metric": "dee2", "metrics": {"mCE (RoboDepth)": "robodepth_mce", "mRR (RoboDepth)": "robodepth_mrr",
                                             "RmCE (from its DEE2)": "robodepth_mce"},
               "published": True, "cells": {}, "row_notes": published.get("robodepth_kitti_c_notes", {})}
    return t
