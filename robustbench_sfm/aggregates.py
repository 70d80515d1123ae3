"""Robustness aggregates over cards, shared by `rbsfm report` and `rbsfm check`.

An aggregate is defined only when every card it needs exists; otherwise it
is reported as incomplete (with what is missing), never averaged over
whatever happens to be there (PROTOCOLS §9.1).

- mu_rmse_natural: mean RMSE over the 15 corruptions at severity 5 (clean excluded);
- mu_rmse_flip_h / mu_rmse_flip_v: mean RMSE over eps 1, 2, 4.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import pandas as pd

from corruptions import NAMES as CORRUPTIONS

from .suites import FLIP_EPSILONS

#: card fields that identify one model run on one dataset (the rows of a leaderboard)
GROUP = ("model", "checkpoint_sha256", "dataset", "split", "seed")


@dataclass
class Aggregate:
    name: str
    value: Optional[float]
    n_parts: int
    missing: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing and self.value is not None


def _mean_of(cards: pd.DataFrame, parts, metric: str) -> tuple[Optional[float], list]:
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


def aggregates_of(cards: pd.DataFrame) -> list[Aggregate]:
    """Every aggregate for the cards of one group (one model run on one dataset)."""
    return [mu_rmse_natural(cards), mu_rmse_flip(cards, "h"), mu_rmse_flip(cards, "v")]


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
                rows.append({**dict(zip(keys, ident)), "aggregate": agg.name, "value": agg.value,
                             "missing": agg.missing})
    return pd.DataFrame(rows)
