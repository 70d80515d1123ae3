"""What every table is made of: a row per model run, a cell per (row, column) and where each cell's value
comes from (`Cell`: the card means it is a function of), so `tables.attach_intervals` can give every number its
interval. Shared by the table builders (tables.py), the leaderboard and RoboDepth's tables."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

METRIC = "rmse"


def single(*means):
    return means[0]


def mean_of(*means):
    return sum(means) / len(means)


@dataclass(frozen=True)
class Cell:
    """Where a table cell's number comes from: f of the means of its sources,
    each a (card key, metric); its interval resamples those (evidence.py)."""

    sources: tuple
    f: Callable = single


def row_label(df: pd.DataFrame) -> pd.Series:
    short = df["weights_sha256"].fillna("").astype(str).str[:8]
    return df["model"].astype(str) + np.where(short != "", " (" + short + ")", "")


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


def set_column(t: pd.DataFrame, col, values: pd.Series, cells: dict) -> None:
    t[col] = values.reindex(t.index)
    t.attrs.setdefault("cells", {}).update({(r, col): cell for r, cell in cells.items() if r in t.index})


def column_of(df: pd.DataFrame, name: str, metric: str, level=None, images=None) -> tuple[pd.Series, dict]:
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
    return _first_per_row(part, metric)


def column_on_row_images(df: pd.DataFrame, name: str, metric: str, eps: float, images: dict) -> tuple[pd.Series, dict]:
    """As `column_of` at level ``eps``, for the rows of ``images`` only, each preferring the card on its own image
    set ``images[row]``, else the one on the most images."""
    part = df[(df["perturbation"] == name) & (df["level"] == eps)]
    if metric not in part:
        return pd.Series(dtype=float), {}
    part = part[part[metric].notna() & part["row"].isin(images)]
    same = part["images"].fillna("") == part["row"].map(images) if "images" in part else False
    part = part.assign(_same=same).sort_values(["_same", "n_images"], ascending=False, kind="stable")
    return _first_per_row(part, metric)


def _first_per_row(part: pd.DataFrame, metric: str) -> tuple[pd.Series, dict]:
    """The first card of each row (the caller has put the preferred one first): its metric and its cell."""
    part = part.drop_duplicates("row", keep="first")
    return part.set_index("row")[metric], {r: Cell(((k, metric),)) for r, k in zip(part["row"], part["key"],
                                                                                    strict=True)}


def minus(a, b):
    return a - b


# ----------------------------------------------------------------- paired comparisons of two models' cards
def first_row_of_model(df: pd.DataFrame) -> dict[str, str]:
    """model name -> its (first) row label."""
    out: dict[str, str] = {}
    for r, m in zip(df["row"], df["model"], strict=True):
        out.setdefault(m, r)
    return out


def cards_by_perturbation(df: pd.DataFrame, row: str) -> dict[tuple, str]:
    """(perturbation, level) -> card key of one row (level None for clean and the like)."""
    part = df[df["row"] == row]
    return {(p, None if pd.isna(lv) else float(lv)): k
            for p, lv, k in zip(part["perturbation"], part["level"], part["key"], strict=True)}


def group_difference(k: int):
    """f(*means) = mean of the first k means - mean of the other k (model A's cards of a group, model B's)."""
    def f(*means):
        return sum(means[:k]) / k - sum(means[k:]) / k

    f.__name__ = f"group_difference_{k}"
    return f


def difference_cell(a: list, b: list, metric: str, values: dict) -> tuple[Cell, float] | None:
    """A − B of two equally long lists of card keys (one each: a paired difference; several: the
    difference of their means), with its value; None when a card or its value is missing."""
    if not a or any(k is None or pd.isna(values.get(k)) for k in a + b):
        return None
    value = sum(values[k] for k in a) / len(a) - sum(values[k] for k in b) / len(b)
    if len(a) == 1:
        return Cell(((a[0], metric), (b[0], metric)), minus), value
    return Cell(tuple((k, metric) for k in a + b), group_difference(len(a))), value


def difference_table(rows: dict[str, dict], columns: list, cells: dict, metric: str, **attrs) -> pd.DataFrame:
    """The table of rows {label: {column: value}}, its columns in the order of ``columns`` (those no row
    has left out), with its cells and ``attrs``; empty when no row has a value."""
    rows = {label: row for label, row in rows.items() if row}
    if not rows:
        return pd.DataFrame()
    t = pd.DataFrame.from_dict(rows, orient="index", dtype=float)
    t = t[[c for c in columns if c in t.columns]]
    t.attrs = {"metric": metric, "cells": {k: v for k, v in cells.items() if k[1] in t.columns}, **attrs}
    return t
