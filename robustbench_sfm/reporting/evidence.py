"""The evidence behind a section's numbers: the cards' per-unit values, and
the intervals (intervals.py) of card metrics, aggregates, paired
differences and rank bands computed from them.

Units: a depth or K metric is a mean over the card's images (`per_image`,
paired across cards by the digest of the sample ids); a pose metric is a
mean over devkit segments (t_err, r_err) or 5-frame snippets (ATE), and its
units are the 100 m stretches of GT path they start in (`per_segment`),
paired across the cards of one run's frames by the digest of that layout.
Cards of different units cannot be paired: an aggregate or difference over
them has no interval (and `paired_difference` refuses, naming both cards).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..cards import decode, per_image
from ..errors import InputError
from .intervals import RESAMPLES, Interval, Part, UnitSet, none, paired_interval

POSE_SEGMENT = ("t_err", "r_err")
POSE_SNIPPET = ("ate", "ate_std")


def _identity(m):
    return m


def _minus(a, b):
    return a - b


class Units:
    """What one card metric averages: the unit set's key and size, the part(s)
    and the function of their means that gives the metric."""

    def __init__(self, key: str, n: int, parts: list[Part], f: Callable | None = None, what: str = "images",
                 values: np.ndarray | None = None):
        self.key, self.n, self.parts, self.f, self.what = key, n, parts, f or (lambda m: m), what
        self.values = values  # the per-unit values, for a metric that is their plain mean (pairing)


def units_of(card: dict, metric: str) -> Units | str:
    """The Units of ``metric`` on ``card``, or why it has none."""
    if metric in POSE_SEGMENT + POSE_SNIPPET:
        ps = card.get("per_segment")
        if not ps:
            return "no per-segment values (a schema-1 card)"
        n = int(ps["n_units"])
        if metric in POSE_SEGMENT:
            block, vals = decode(ps["segments"]["block"], "<i4"), decode(ps["segments"][metric])
            return Units(ps["units_sha256"], n, [Part.sums(np.bincount(block, vals, n), np.bincount(block, None, n))],
                         what="100 m stretches")
        block, track, ate = (decode(ps["snippets"]["block"], "<i4"), decode(ps["snippets"]["track"], "<i4"),
                             decode(ps["snippets"]["ate"]))
        if metric == "ate":
            return Units(ps["units_sha256"], n, [Part.sums(np.bincount(block, ate, n), np.bincount(block, None, n))],
                         what="100 m stretches")
        # ate_std: the pair-weighted mean of each trajectory's std of its snippets' ATE
        parts, weights = [], []
        for t in np.unique(track):
            m = track == t
            cnt = np.bincount(block[m], None, n)
            parts += [Part.sums(np.bincount(block[m], ate[m], n), cnt),
                      Part.sums(np.bincount(block[m], ate[m] ** 2, n), cnt)]
            weights.append(float(m.sum()))
        w = np.array(weights) / sum(weights)

        def std(*means):
            return sum(wk * np.sqrt(np.maximum(means[2 * k + 1] - means[2 * k] ** 2, 0.0)) for k, wk in enumerate(w))

        return Units(ps["units_sha256"], n, parts, std, "100 m stretches")
    values = per_image(card, metric)
    if values is None:
        return "no per-image values" + (" (a schema-1 card)" if card.get("schema_version", 1) < 2 else "")
    return Units(card["per_image"]["ids_sha256"], len(values), [Part.of(values)], values=values)


def shared_images(card_a: dict, card_b: dict) -> int:
    """How many images two cards both scored, at the head of their per-image values: the one place that
    decides it. All of them where they scored the same samples (the same digest of ids); else, for two
    cards of the same data and split that each scored the split's first N samples (`images` 'firstN', or
    absent: all of it; per-image values come in the split's order), the first min(N) are the same
    samples; cards of other data, or without per-image values, share none (0)."""
    pa, pb = card_a.get("per_image") or {}, card_b.get("per_image") or {}
    if not pa or not pb:
        return 0
    if pa.get("ids_sha256") == pb.get("ids_sha256"):
        return int(pa.get("n", 0))
    da, db = card_a["dataset"], card_b["dataset"]
    prefix = all(d.get("images") is None or str(d["images"]).startswith("first") for d in (da, db))
    subset = any(d.get("images") is not None for d in (da, db))  # two whole splits with other ids share nothing
    if (da["name"], da["split"]) != (db["name"], db["split"]) or not prefix or not subset:
        return 0
    return min(int(pa.get("n", 0)), int(pb.get("n", 0)))


class Evidence:
    """Intervals from a set of cards (one report section, or any cards)."""

    def __init__(self, cards: list[dict], resamples: int = RESAMPLES):
        self.cards = {c["key"]: c for c in cards}
        self.resamples = resamples
        self._cache: dict = {}
        self._done: set = set()

    def card(self, key: str) -> dict:
        return self.cards[key]

    def unit_key(self, source: tuple[str, str]):
        """The unit set a (card key, metric) resamples (None without per-unit values)."""
        u = self._units(*source)
        return None if isinstance(u, str) else (u.key, u.n)

    def _units(self, key: str, metric: str) -> Units | str:
        card = self.cards.get(key)
        if card is None:
            return f"no card {key}"
        return units_of(card, metric)

    def combine(self, sources: list[tuple[str, str]], f: Callable, estimate: float | None = None,
                replicates: bool = False):
        """The interval of f(*means of sources), each source a (card key, metric);
        ``estimate`` replaces the resampled estimate (the value shown, computed
        from the cards' means). With ``replicates``, (interval, bootstrap values)."""
        cache_key = (tuple(sources), f, estimate, replicates)
        if cache_key in self._cache:
            return self._cache[cache_key]
        units = [self._units(k, m) for k, m in sources]
        why = next((u for u in units if isinstance(u, str)), None)
        of = None
        if why is None and len({(u.key, u.n) for u in units}) > 1:
            units, of, why = self._on_shared_images(sources, units)
        if why is not None:
            out = none(estimate if estimate is not None else float("nan"), why)
            return (out, None) if replicates else out
        if of is not None:
            estimate = None  # the cards' own means are over other images: the estimate is the shared images'
        unit_set = UnitSet(units[0].n, units[0].key, self.resamples)
        parts, spans = [], []
        for u in units:
            spans.append((len(parts), len(parts) + len(u.parts), u.f))
            parts += u.parts

        def g(*means):
            return f(*[fu(*means[a:b]) for a, b, fu in spans])

        h = unit_set.add(parts, g)
        iv = unit_set.intervals()[h]
        if estimate is not None:
            iv = Interval(float(estimate), iv.lo, iv.hi, iv.se, iv.n, iv.why)
        if of is not None:
            iv = replace(iv, of=of)
        out = (iv, unit_set.replicates(h)) if replicates else iv
        self._cache[cache_key] = out
        return out

    def _on_shared_images(self, sources, units) -> tuple[list, tuple | None, str | None]:
        """The units of ``sources`` cut to the images all their cards scored (shared_images), for plain
        per-image means; (units, the fewest and most images a card scored, None) or why they cannot be."""
        cards = [self.cards[k] for k, _ in sources]
        k = min(shared_images(cards[0], c) for c in cards[1:])
        if k == 0 or any(u.values is None for u in units):
            return units, None, "its cards were measured on different images"
        first = cards[0]["dataset"]
        key = f"{first['name']}|{first['split']}|first{k}"
        cut = [Units(key, k, [Part.of(u.values[:k])], values=u.values[:k]) for u in units]
        counts = [u.n for u in units]
        return cut, (min(counts), max(counts)), None

    def metric(self, key: str, metric: str) -> Interval:
        """The interval of one card metric (its estimate: the card's value)."""
        value = self.cards[key]["metrics"].get(metric)
        return self.combine([(key, metric)], _identity, value)

    def precompute(self, pairs) -> None:
        """The intervals of many (card key, metric) at once: one resample matrix
        and one matrix product per unit set, instead of one per number."""
        by_units: dict = {}
        for key, metric in dict.fromkeys(pairs):
            if key not in self.cards or ((key, metric), _identity) in self._done:
                continue
            u = self._units(key, metric)
            value = self.cards[key]["metrics"].get(metric)
            cache_key = (((key, metric),), _identity, value, False)
            if isinstance(u, str):
                self._cache[cache_key] = none(value if value is not None else float("nan"), u)
                continue
            by_units.setdefault((u.key, u.n), []).append((cache_key, u, value))
        for (ukey, n), items in by_units.items():
            unit_set = UnitSet(n, ukey, self.resamples)
            handles = [unit_set.add(u.parts, u.f) for _, u, _ in items]
            ivs = unit_set.intervals()
            for (cache_key, _, value), h in zip(items, handles, strict=True):
                iv = ivs[h]
                self._cache[cache_key] = Interval(float(value), iv.lo, iv.hi, iv.se, iv.n, iv.why) \
                    if value is not None else iv
        self._done.update((p, _identity) for p in pairs)

    def difference(self, key_a: str, key_b: str, metric: str) -> Interval:
        """mean(a - b) over the images both cards scored (shared_images; intervals.paired_differences),
        its estimate and interval both; none, when they share no image. On fewer images than either card
        scored, the interval says how many each scored (`Interval.of`). Pose metrics (means over the
        segments of 100 m stretches, one layout for a run's cards): the difference of the two means,
        resampled by stretch."""
        cache_key = ("difference", key_a, key_b, metric)
        if cache_key in self._cache:
            return self._cache[cache_key]
        ua, ub = self._units(key_a, metric), self._units(key_b, metric)
        if isinstance(ua, Units) and isinstance(ub, Units) and ua.values is not None and ub.values is not None:
            k = shared_images(self.cards[key_a], self.cards[key_b])
            if k == 0:
                out = none(float("nan"), "its cards share no image")
            elif (ua.key, ua.n) == (ub.key, ub.n):
                out = paired_interval(ua.values, ub.values, ua.key, self.resamples)
            else:
                a, b = self.cards[key_a], self.cards[key_b]
                key = f"{a['dataset']['name']}|{a['dataset']['split']}|first{k}"
                out = replace(paired_interval(ua.values[:k], ub.values[:k], key, self.resamples), of=(ua.n, ub.n))
        else:
            a, b = self.cards[key_a]["metrics"].get(metric), self.cards[key_b]["metrics"].get(metric)
            out = self.combine([(key_a, metric), (key_b, metric)], _minus,
                               None if a is None or b is None else a - b)
        self._cache[cache_key] = out
        return out


def paired_difference(card_a: dict, card_b: dict, metric: str, resamples: int = RESAMPLES) -> Interval:
    """The difference a - b of a metric between two cards on the same images,
    with its paired interval. Cards of different images are an InputError
    naming both: their per-image values cannot be paired."""
    ua, ub = units_of(card_a, metric), units_of(card_b, metric)
    for card, u in ((card_a, ua), (card_b, ub)):
        if isinstance(u, str):
            raise InputError(f"card {_label(card)} ({card['key']}) has {u}: nothing to pair on {metric}")
    if (ua.key, ua.n) != (ub.key, ub.n) and (ua.values is None or shared_images(card_a, card_b) == 0):
        raise InputError(f"cannot pair {metric} of card {_label(card_a)} ({card_a['key']}, {ua.n} {ua.what}) with "
                         f"card {_label(card_b)} ({card_b['key']}, {ub.n} {ub.what}): they share no sample")
    return Evidence([card_a, card_b], resamples).difference(card_a["key"], card_b["key"], metric)


def _label(card: dict) -> str:
    p = card["perturbation"]
    lvl = "" if p.get("level") is None else f"@{p['level']:g}"
    return f"{card['model']['name']} {p['name']}{lvl}"


def cards_frame(cards: list[dict]):
    """The cards' rows (cards.flatten_card) with `<metric>_lo` / `<metric>_hi`: each per-image metric's
    95 % interval (BCa over the card's images, as the report computes it; NaN where there is none,
    e.g. n < 5): what `benchmark()` returns."""
    import pandas as pd

    from ..cards import flatten_card

    df = pd.DataFrame([flatten_card(c) for c in cards])
    if df.empty:
        return df
    metrics = sorted({m for c in cards for m in (c.get("per_image") or {}).get("metrics", {})})
    ev = Evidence(cards)
    ev.precompute([(c["key"], m) for c in cards for m in metrics if c["metrics"].get(m) is not None])
    by_key = {c["key"]: c for c in cards}
    for m in metrics:
        ivs = [ev.metric(k, m) if by_key[k]["metrics"].get(m) is not None else None for k in df["key"]]
        df[f"{m}_lo"] = [iv.lo if iv is not None and iv.available else float("nan") for iv in ivs]
        df[f"{m}_hi"] = [iv.hi if iv is not None and iv.available else float("nan") for iv in ivs]
    return df
