"""Robustness aggregates over cards, shared by `rbsfm report` and `rbsfm check`.

An aggregate is defined only when every card it needs exists; otherwise it
is reported as incomplete (with what is missing), never averaged over
whatever happens to be there (docs/PROTOCOLS.md §9.1).

- mu_rmse_natural: mean RMSE over the 15 corruptions at severity 5 (clean excluded);
- mu_rmse_flip_h / mu_rmse_flip_v: mean RMSE over eps 1, 2, 4;
- RoboDepth's scores (docs/PROTOCOLS.md §9.2) over this benchmark's 15 corruptions,
  hence named `mce_15` / `mrr_15` (RoboDepth's own use 18): DEE2 =
  (mean abs_rel - mean a1 + 1) / 2 over the severities present,
  CE_i = DEE2_i / DEE2_base,i, RR_i = (1 - DEE2_i) / (1 - DEE2_clean);
  mCE / mRR are their means in %, with the severities they were computed over;
- pgd_auc: area under the RMSE-vs-eps curve from clean (eps 0) to eps 16
  (trapezoid, in m x eps units), only with every eps of the pgd suite;
- pose: t_err under corruption (mean over the 15) against clean.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from ..cards import RUN_IDENTITY
from ..suites import FLIP_EPSILONS, PGD_EPSILONS

#: card fields that identify one model run on one dataset (the rows of a leaderboard)
GROUP = RUN_IDENTITY
#: the perturbation kind each aggregate is made of (the gate scopes tolerances by it)
AGGREGATE_KIND = {"mu_rmse_natural": "corruption", "mrr_15": "corruption", "mce_15": "corruption",
                  "t_err_natural": "corruption", "mu_rmse_flip_h": "attack", "mu_rmse_flip_v": "attack",
                  "pgd_auc": "attack"}


@dataclass
class Aggregate:
    name: str
    value: float | None
    n_parts: int
    missing: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing and self.value is not None


def _mean_of(cards: pd.DataFrame, parts, metric: str) -> tuple[float | None, list]:
    """Mean of `metric` over the (perturbation, level) parts, None unless all exist."""
    values, missing = [], []
    for name, level in parts:
        hit = cards[(cards["perturbation"] == name) & (cards["level"] == level)] if metric in cards else cards.iloc[0:0]
        hit = hit[hit[metric].notna()]
        if len(hit):
            values.append(float(hit[metric].iloc[0]))
        else:
            missing.append(f"{name}@{level:g}")
    return (sum(values) / len(values) if values and not missing else None), missing


def mu_rmse_natural(cards: pd.DataFrame, metric: str = "rmse") -> Aggregate:
    value, missing = _mean_of(cards, [(n, 5.0) for n in CORRUPTIONS], metric)
    return Aggregate("mu_rmse_natural", value, len(CORRUPTIONS), missing)


def mu_rmse_flip(cards: pd.DataFrame, direction: str, metric: str = "rmse") -> Aggregate:
    name = f"flip_{direction}"
    value, missing = _mean_of(cards, [(name, float(e)) for e in FLIP_EPSILONS], metric)
    return Aggregate(f"mu_rmse_{name}", value, len(FLIP_EPSILONS), missing)


def dee2(abs_rel: float, a1: float) -> float:
    """RoboDepth's DEE2 from (severity-averaged) abs rel and delta < 1.25."""
    return (abs_rel - a1 + 1.0) / 2.0


def corruption_dee2(cards: pd.DataFrame) -> tuple[dict[str, float], float | None, list]:
    """({corruption: DEE2 over its severities}, clean DEE2, severities used).
    A corruption counts only with the same severities as the others."""
    corr = cards[cards["kind"] == "corruption"] if "kind" in cards else cards.iloc[0:0]
    if not {"abs_rel", "a1"} <= set(cards.columns):
        return {}, None, []
    sev = {n: set(g["level"]) for n, g in corr.groupby("perturbation")}
    common = sorted(set.intersection(*sev.values())) if sev else []
    out = {}
    for name in CORRUPTIONS:
        g = corr[(corr["perturbation"] == name) & corr["level"].isin(common)]
        if len(g) == len(common) and common:
            out[name] = dee2(float(g["abs_rel"].mean()), float(g["a1"].mean()))
    clean = cards[cards["perturbation"] == "clean"]
    clean_dee = dee2(float(clean["abs_rel"].iloc[0]), float(clean["a1"].iloc[0])) if len(clean) else None
    return out, clean_dee, [float(v) for v in common]


def mce(dees: dict[str, float], base: dict[str, float]) -> float | None:
    """mean_i DEE2_i / DEE2_base,i in %, over the 15; None unless both have all 15."""
    if set(dees) != set(CORRUPTIONS) or set(base) != set(CORRUPTIONS):
        return None
    return 100.0 * sum(dees[c] / base[c] for c in CORRUPTIONS) / len(CORRUPTIONS)


def mrr(dees: dict[str, float], clean: float | None, names=CORRUPTIONS) -> float | None:
    """mean_i (1 - DEE2_i) / (1 - DEE2_clean) in %; None unless all `names` exist."""
    if clean is None or set(dees) != set(names):
        return None
    return 100.0 * sum((1.0 - dees[c]) / (1.0 - clean) for c in names) / len(names)


def pgd_auc(cards: pd.DataFrame, metric: str = "rmse") -> Aggregate:
    parts = [("clean", None)] + [("pgd", float(e)) for e in PGD_EPSILONS]
    pts, missing = [], []
    for name, level in parts:
        hit = cards[(cards["perturbation"] == name) & (cards["level"].isna() if level is None else cards["level"] == level)]
        if len(hit) and metric in hit and hit[metric].notna().any():
            pts.append((0.0 if level is None else level, float(hit[metric].dropna().iloc[0])))
        else:
            missing.append(name if level is None else f"{name}@{level:g}")
    if missing:
        return Aggregate("pgd_auc", None, len(parts), missing)
    area = sum((b[0] - a[0]) * (a[1] + b[1]) / 2 for a, b in zip(pts, pts[1:], strict=False))
    return Aggregate("pgd_auc", area, len(parts), [])


def pose_under_corruption(cards: pd.DataFrame) -> Aggregate:
    """Mean t_err over the 15 corruptions at severity 5 (compare with clean t_err)."""
    if "t_err" not in cards:
        return Aggregate("t_err_natural", None, len(CORRUPTIONS), [f"{n}@5" for n in CORRUPTIONS])
    value, missing = _mean_of(cards, [(n, 5.0) for n in CORRUPTIONS], "t_err")
    return Aggregate("t_err_natural", value, len(CORRUPTIONS), missing)


def aggregates_of(cards: pd.DataFrame) -> list[Aggregate]:
    """Every aggregate for the cards of one group (one model run on one dataset)
    that does not need another model (mCE needs a baseline: see `robustness_table`)."""
    dees, clean, _ = corruption_dee2(cards)
    rr = mrr(dees, clean)
    return [mu_rmse_natural(cards), mu_rmse_flip(cards, "h"), mu_rmse_flip(cards, "v"),
            Aggregate("mrr_15", rr, len(CORRUPTIONS), [] if rr is not None else sorted(set(CORRUPTIONS) - set(dees))),
            pgd_auc(cards), pose_under_corruption(cards)]


def robustness_table(cards: pd.DataFrame, baseline_model: str = "monodepth2") -> pd.DataFrame:
    """One row per model run (GROUP) of one dataset / split: every aggregate,
    mCE against `baseline_model` (same dataset and split), and what is
    incomplete. A baseline without cards there is an InputError when mCE is
    asked of a run that has corruption cards."""
    rows = []
    if cards.empty:
        return pd.DataFrame(rows)
    keys = [k for k in GROUP if k in cards.columns]
    base = cards[cards["model"] == baseline_model]
    base_dees = corruption_dee2(base)[0] if len(base) else {}
    for ident, part in cards.groupby(keys, dropna=False):
        ident = ident if isinstance(ident, tuple) else (ident,)
        row = dict(zip(keys, ident, strict=True))
        incomplete = {}
        for agg in aggregates_of(part):
            row[agg.name] = agg.value
            if agg.missing and len(agg.missing) < agg.n_parts:
                incomplete[agg.name] = agg.missing
        dees, _, sevs = corruption_dee2(part)
        row["mce_15"] = mce(dees, base_dees) if dees else None
        row["severities"] = sevs
        if dees and not base_dees:
            incomplete["mce_15"] = [f"no corruption cards of the baseline model {baseline_model!r}"]
        elif dees and row["mce_15"] is None:
            incomplete["mce_15"] = sorted(set(CORRUPTIONS) - set(dees)) or ["baseline incomplete"]
        row["incomplete"] = incomplete
        rows.append(row)
    return pd.DataFrame(rows)


def group_aggregates(cards: pd.DataFrame) -> pd.DataFrame:
    """One row per (group, aggregate) that has at least one of its parts:
    GROUP columns, aggregate, value (None when incomplete), missing."""
    rows = []
    if cards.empty:
        return pd.DataFrame(rows)
    keys = [k for k in GROUP if k in cards.columns]
    for ident, part in cards.groupby(keys, dropna=False):
        ident = ident if isinstance(ident, tuple) else (ident,)
        for agg in aggregates_of(part):
            if len(agg.missing) < agg.n_parts:
                rows.append({**dict(zip(keys, ident, strict=True)), "aggregate": agg.name, "value": agg.value,
                             "missing": agg.missing})
    return pd.DataFrame(rows)
