"""`rbsfm check`: compare result cards with a baseline; regressions fail.

The baseline is a CSV (as `rbsfm report` writes to baseline.csv) or a JSON
list of rows with columns model, dataset, split, perturbation, level and any
of the metrics. Errors (abs_rel, sq_rel, rmse, rmse_log) regress when they
grow by more than ``tolerance`` (relative); accuracies (a1, a2, a3) when they
shrink by more. A baseline row without a matching card is a failure too.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from .errors import InputError
from .results import CardError, load_cards

LOWER_IS_BETTER = ("abs_rel", "sq_rel", "rmse", "rmse_log")
HIGHER_IS_BETTER = ("a1", "a2", "a3")
KEY = ("model", "dataset", "split", "perturbation", "level")


@dataclass
class Finding:
    row: dict
    metric: str
    baseline: float
    current: float | None
    status: str  # ok | regression | missing

    def line(self) -> str:
        what = "/".join(str(self.row[k]) for k in KEY)
        if self.status == "missing":
            return f"MISSING     {what}: no result card"
        return (f"{self.status.upper():<11} {what} {self.metric}: {self.current:.4f} "
                f"(baseline {self.baseline:.4f})")


def read_baseline(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"baseline file {path} does not exist")
    try:
        if path.suffix == ".json":
            df = pd.DataFrame(json.loads(path.read_text()))
        else:
            df = pd.read_csv(path)
    except (ValueError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read baseline {path}: {exc}") from exc
    missing = [k for k in KEY if k not in df.columns]
    if missing:
        raise InputError(f"baseline {path}: missing column(s) {', '.join(missing)}")
    if not any(m in df.columns for m in LOWER_IS_BETTER + HIGHER_IS_BETTER):
        raise InputError(f"baseline {path}: no metric column (one of {', '.join(LOWER_IS_BETTER + HIGHER_IS_BETTER)})")
    return df


def compare(baseline: pd.DataFrame, cards: pd.DataFrame, tolerance: float) -> list[Finding]:
    findings = []
    for _, row in baseline.iterrows():
        sel = cards
        for k in KEY:
            if k not in sel.columns:
                sel = sel.iloc[0:0]
                break
            v = row[k]
            sel = sel[sel[k].isna()] if pd.isna(v) else sel[sel[k] == v]
        metrics = [m for m in LOWER_IS_BETTER + HIGHER_IS_BETTER if m in baseline.columns and pd.notna(row[m])]
        if sel.empty:
            findings.append(Finding(row.to_dict(), "", float("nan"), None, "missing"))
            continue
        for m in metrics:
            cur, base = float(sel[m].mean()), float(row[m])
            worse = cur > base * (1 + tolerance) if m in LOWER_IS_BETTER else cur < base * (1 - tolerance)
            findings.append(Finding(row.to_dict(), m, base, cur, "regression" if worse else "ok"))
    return findings


def run_check(baseline: str, results: str = "results", tolerance: float = 0.05) -> tuple[bool, list[Finding]]:
    if tolerance < 0:
        raise InputError(f"--tolerance must be >= 0, got {tolerance}")
    base = read_baseline(baseline)
    try:
        cards = load_cards(results)
    except CardError as exc:  # a CI job must see an input error (2), never "regression" (1)
        raise InputError(f"cannot read card {exc}") from exc
    findings = compare(base, cards, tolerance)
    return all(f.status == "ok" for f in findings), findings
