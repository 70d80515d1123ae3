"""One rule picks a card, wherever several answer the same question (report, page, compare, check).

Two cards answer the same question when they are of one model run (model, weights, data, split, seed)
and one perturbation at one level: they may differ in suite version, in which images they scored, or
in the budget that named them apart. The rule: a card of its suite's current version first (an older
version's card is used only where no current one exists, and is then marked stale in every output);
among those, the one on the most images; among those, the first found (the results folder's order).
"""
from __future__ import annotations

import pandas as pd

from ..suites import SUITES

STALE = "°"  # after a number: its card is from an older version of its suite (no current card answers it)


def is_stale(suite: str | None, version) -> bool:
    """Whether a card of suite ``suite`` at ``version`` is from an older version than this rbsfm's (a card of
    an unknown suite, a plugin's or a removed one, is not called stale: there is nothing newer to prefer)."""
    current = SUITES.get(suite) if isinstance(suite, str) else None
    return current is not None and version is not None and str(version) != current.version


QUESTION = ("model", "weights_sha256", "dataset", "split", "seed", "perturbation", "level", "corruption_depth",
            "corrupted_from", "reference")  # a label-free card answers another question than a GT one


def protocol_of_question(version: str) -> str:
    """A card's protocol version without its suite's: the depth protocol, harness and pose alignment."""
    return ";".join(p for p in str(version).split(";") if not p.startswith("suite:"))


def preference_order(df: pd.DataFrame) -> pd.DataFrame:
    """The cards' rows, best answer first (the rule above), with a `stale` column."""
    df = df.copy()
    df["stale"] = [is_stale(s, v) for s, v in zip(df.get("suite", [None] * len(df)),
                                                   df.get("suite_version", [None] * len(df)), strict=True)]
    n = df["n_images"] if "n_images" in df else pd.Series(0, index=df.index)
    return df.assign(_n=-n.fillna(0)).sort_values(["stale", "_n"], kind="stable").drop(columns="_n")


def chosen(df: pd.DataFrame, by=("row", "perturbation", "level")) -> pd.DataFrame:
    """One card per question (``by``; default a table's row, perturbation and level), by the rule, in the
    order the cards came (with `stale`)."""
    return preference_order(df).drop_duplicates(list(by), keep="first").sort_index()


def chosen_cards(cards: list[dict]) -> list[dict]:
    """The card dicts that answer their question by the rule (one per QUESTION), in the order they came;
    each chosen stale card is marked `_stale` (a copy)."""
    from ..cards import identity

    def rank(c):
        s = c.get("suite") or {}
        return (is_stale(s.get("name"), s.get("version")), -int(c.get("n_images") or 0))

    best: dict = {}
    for i, c in enumerate(cards):
        ident = identity(c)
        q = (*(ident[k] for k in QUESTION), protocol_of_question(ident["protocol_version"]))
        if q not in best or rank(c) < rank(cards[best[q]]):
            best[q] = i
    out = []
    for i in sorted(best.values()):
        c = cards[i]
        s = c.get("suite") or {}
        out.append({**c, "_stale": True} if is_stale(s.get("name"), s.get("version")) else c)
    return out


def _stale_card(c: dict) -> bool:
    s = c.get("suite") or {}
    return is_stale(s.get("name"), s.get("version"))


def chosen_pairs(cards_a: list[dict], cards_b: list[dict]) -> list[tuple[dict, dict]]:
    """Per question both models answer (QUESTION but the model's), the pair of cards the rule picks: of one
    suite version (a difference across versions compares two measurements of other things), current
    before stale, on the most shared images (evidence.shared_images; without per-image values, the same
    images); in A's order. A pair of a stale card is marked `_stale` on both (copies)."""
    from ..cards import identity
    from .evidence import shared_images

    def question(c):
        i = identity(c)
        return (*(i[k] for k in QUESTION if k not in ("model", "weights_sha256")),
                protocol_of_question(i["protocol_version"]))

    def shared(a, b):
        if a.get("per_image") and b.get("per_image"):
            return shared_images(a, b)
        return int(a.get("n_images") or 0) if identity(a)["images"] == identity(b)["images"] else 0

    by_q: dict = {}
    for c in cards_b:
        by_q.setdefault(question(c), []).append(c)
    best: dict = {}
    for i, a in enumerate(cards_a):
        for b in by_q.get(question(a), []):
            k = shared(a, b)
            if k == 0 or a["protocol"]["version"] != b["protocol"]["version"]:
                continue
            rank = (_stale_card(a) or _stale_card(b), -k, i)
            q = question(a)
            if q not in best or rank < best[q][0]:
                best[q] = (rank, a, b)
    out = []
    for rank, a, b in sorted(best.values(), key=lambda v: v[0][2]):
        out.append(({**a, "_stale": True}, {**b, "_stale": True}) if rank[0] else (a, b))
    return out
