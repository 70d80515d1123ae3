"""How sure is a number? A 95 % interval and a standard error for every
number rbsfm reports, from the per-unit values the cards keep.

Every number here is a smooth function of *means over units*: a card metric
is the mean over its images (or, for pose, over the devkit segments of the
resampled stretches of path); an aggregate (µRMSE, DEE₂, mCE, mRR, PGD AUC,
t_err under corruption) is a function of several cards' means; a paired
difference is the mean of per-image differences. So one engine serves all:

- **One resample matrix per unit set.** The units of a split (its images, by
  the digest of their ids; a run's path stretches, by the digest of their
  layout) are resampled by one seeded matrix of counts (B x n), shared by
  every card over those units. The cards of one model under every
  perturbation, and of every model on that split, are resampled *jointly*:
  the paired design that makes an aggregate's interval honest (and narrower)
  and a difference between models paired. The seed is a hash of the unit set,
  so the same cards give the same intervals on every run.
- **Vectorised**: every resampled mean of every card is one matrix product
  (counts x per-unit values), not a loop; `scipy.stats.bootstrap` resamples
  per call, so it can neither share one resample matrix across cards (no
  pairing) nor do thousands of cards in seconds. The tests check this engine
  against it.
- **BCa** (bias-corrected and accelerated, Efron 1987), not the plain
  percentile interval: per-image depth errors are skewed (a long right tail
  of bad images), where percentile intervals under-cover at small n; BCa's
  correction needs a jackknife, which for functions of means is closed form
  (leave-one-unit-out means), so it costs nothing extra.
- **n < 5 units: no interval** (said so), and a number without per-unit
  values (a schema-1 card, a published figure) has none either.
- **n < 30 units: approximate.** Measured on lognormal per-image errors and on
  the demo's own values, nominal 95 % intervals covered 79-87 % at n = 8,
  90-94 % at n = 50 and 93-96 % at n = 200; so an interval on fewer than
  SMALL_SAMPLE units is marked approximate wherever it is shown, and a
  difference on so few is never called resolved (`Interval.resolved`).
"""
from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from statistics import NormalDist

import numpy as np

RESAMPLES = 10_000
LEVEL = 0.95
MIN_UNITS = 5
SMALL_SAMPLE = 30  # fewer units: the interval is approximate and nothing is called resolved
APPROXIMATE = "≈"  # the mark of an approximate interval in every table
_ND = NormalDist()


@dataclass(frozen=True)
class Interval:
    """An estimate with its 95 % interval and bootstrap standard error (lo,
    hi, se are None when there is no interval; `why` says why)."""

    estimate: float
    lo: float | None = None
    hi: float | None = None
    se: float | None = None
    n: int = 0  # units resampled
    why: str = ""  # why there is no interval
    #: a paired difference of cards that scored more images than they share: how many each scored (it rests on
    #: the n they share: evidence.shared_images)
    of: tuple[int, int] | None = None

    @property
    def partial(self) -> str:
        """'' or what a cell says of a number that rests on fewer images than its cards scored."""
        return f"on the {self.n} images both cards scored ({self.of[0]} and {self.of[1]})" if self.of else ""

    @property
    def available(self) -> bool:
        return self.lo is not None

    def excludes(self, value: float = 0.0) -> bool:
        return self.available and not (self.lo <= value <= self.hi)

    @property
    def approximate(self) -> bool:
        """An interval on fewer than SMALL_SAMPLE units: its coverage is below its nominal level."""
        return self.available and self.n < SMALL_SAMPLE

    def resolved(self, value: float = 0.0) -> bool:
        """The interval excludes ``value`` and rests on at least SMALL_SAMPLE units."""
        return self.excludes(value) and not self.approximate

    def as_dict(self) -> dict:
        return {"estimate": self.estimate, "lo": self.lo, "hi": self.hi, "se": self.se, "n": self.n,
                **({"approximate": True} if self.approximate else {}), **({"why": self.why} if self.why else {}),
                **({"of": list(self.of)} if self.of else {})}


def none(estimate: float, why: str, n: int = 0) -> Interval:
    return Interval(float(estimate) if estimate is not None else float("nan"), n=n, why=why)


@lru_cache(maxsize=4)
def resample_counts(n: int, key: str, resamples: int = RESAMPLES) -> np.ndarray:
    """B x n counts: how often each of n units is drawn in each of B resamples
    (multinomial, as drawing n units with replacement), seeded by ``key``
    (kept for the unit sets used last; read-only)."""
    seed = int.from_bytes(hashlib.sha256(f"{key}|{resamples}".encode()).digest()[:8], "little")
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n, size=(resamples, n))
    rows = np.repeat(np.arange(resamples), n)
    counts = np.bincount(rows * n + draws.ravel(), minlength=resamples * n).reshape(resamples, n)
    counts = counts.astype(np.float64)
    counts.flags.writeable = False
    return counts


@dataclass
class Part:
    """A mean over units: sum(values[k] * weights[k]) / sum(weights[k]) (a
    weight 0 leaves a unit out, e.g. an image without valid GT)."""

    values: np.ndarray
    weights: np.ndarray

    @classmethod
    def of(cls, per_unit: np.ndarray) -> Part:
        v = np.asarray(per_unit, dtype=np.float64)
        ok = np.isfinite(v)
        return cls(np.where(ok, v, 0.0), ok.astype(np.float64))

    @classmethod
    def sums(cls, sums: np.ndarray, counts: np.ndarray) -> Part:
        """A unit that holds several items (a block of segments): their sum and count."""
        return cls(np.asarray(sums, dtype=np.float64), np.asarray(counts, dtype=np.float64))

    def mean(self) -> float:
        w = self.weights.sum()
        return float((self.values * self.weights).sum() / w) if w else float("nan")


@dataclass
class _Stat:
    parts: list[Part]
    f: Callable[..., np.ndarray]  # f(mean_1, ..., mean_k) -> value; vectorised over resamples / units


@dataclass
class UnitSet:
    """The resampling of one set of units (a split's images, or a run's
    stretches of path): add statistics, then `intervals()` computes them all
    with one shared resample matrix."""

    n: int
    key: str
    resamples: int = RESAMPLES
    level: float = LEVEL
    _stats: list[_Stat] = field(default_factory=list)
    _replicates: dict = field(default_factory=dict)  # handle -> its B bootstrap values (after intervals())

    def add(self, parts: list[Part], f: Callable[..., np.ndarray] | None = None) -> int:
        """A statistic f of the parts' means (default: the one part's mean); returns its handle."""
        for p in parts:
            if len(p.values) != self.n:
                raise ValueError(f"a part has {len(p.values)} units, its unit set {self.n}")
        self._stats.append(_Stat(parts, f or (lambda m: m)))
        return len(self._stats) - 1

    def intervals(self) -> list[Interval]:
        if not self._stats:
            return []
        columns = [p for s in self._stats for p in s.parts]
        V = np.stack([p.values * p.weights for p in columns], axis=1)  # n x m
        W = np.stack([p.weights for p in columns], axis=1)
        sums, totals = V.sum(axis=0), W.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            hat = sums / totals
            jack = (sums - V) / (totals - W)  # n x m: leave one unit out
        boot = None
        if self.n >= MIN_UNITS:
            C = resample_counts(self.n, self.key, self.resamples)
            with np.errstate(invalid="ignore", divide="ignore"):
                boot = (C @ V) / (C @ W)  # B x m
        out, j = [], 0
        for s in self._stats:
            k = len(s.parts)
            est = float(s.f(*hat[j : j + k]))
            if boot is None:
                out.append(none(est, f"n < {MIN_UNITS} ({self.n} {'units' if self.n != 1 else 'unit'})", self.n))
            else:
                with np.errstate(invalid="ignore", divide="ignore"):
                    theta_b = np.asarray(s.f(*[boot[:, j + i] for i in range(k)]), dtype=np.float64)
                    theta_j = np.asarray(s.f(*[jack[:, j + i] for i in range(k)]), dtype=np.float64)
                self._replicates[len(out)] = theta_b
                out.append(bca(est, theta_b, theta_j, self.level, self.n))
            j += k
        return out

    def replicates(self, handle: int) -> np.ndarray | None:
        """The bootstrap values of a statistic (paired with every other one of this unit set)."""
        return self._replicates.get(handle)


def bca(estimate: float, boot: np.ndarray, jack: np.ndarray, level: float = LEVEL, n: int = 0) -> Interval:
    """The BCa interval of ``estimate`` from its bootstrap replicates and its
    jackknife (leave-one-out) values."""
    if not np.isfinite(estimate):
        return none(estimate, "the estimate is not finite", n)
    boot = boot[np.isfinite(boot)]
    jack = jack[np.isfinite(jack)]
    if len(boot) < 2:
        return none(estimate, "no finite resample", n)
    se = float(np.std(boot, ddof=1))
    if se == 0.0:  # every resample gives the estimate (all units equal)
        return Interval(estimate, estimate, estimate, 0.0, n)
    below = (np.count_nonzero(boot < estimate) + 0.5 * np.count_nonzero(boot == estimate)) / len(boot)
    below = min(max(below, 0.5 / len(boot)), 1 - 0.5 / len(boot))
    z0 = _ND.inv_cdf(below)
    d = jack.mean() - jack
    denom = 6.0 * float(np.sum(d**2)) ** 1.5
    a = float(np.sum(d**3)) / denom if denom > 0 else 0.0
    alpha = (1.0 - level) / 2.0
    qs = []
    for z in (_ND.inv_cdf(alpha), _ND.inv_cdf(1.0 - alpha)):
        zz = z0 + (z0 + z) / (1.0 - a * (z0 + z))
        qs.append(_ND.cdf(zz))
    lo, hi = np.quantile(boot, qs)
    return Interval(estimate, float(lo), float(hi), se, n)


def paired_differences(a, b) -> np.ndarray:
    """Per unit, a - b where both sides scored it, NaN where either did not
    (no valid GT, a failed prediction). The one definition of a paired
    difference: its mean is over the units both cards scored, which is not
    mean(a) - mean(b) when their NaN patterns differ (compare, the versus
    marks, robustness drops and the gate's noise rule all use it)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired values of different lengths: {a.shape} and {b.shape}")
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(a) & np.isfinite(b), a - b, np.nan)


def paired_interval(a, b, key: str, resamples: int = RESAMPLES, level: float = LEVEL) -> Interval:
    """mean(a - b) over the units both scored, with its BCa interval."""
    return mean_interval(paired_differences(a, b), key, resamples, level)


def mean_interval(values, key: str = "values", resamples: int = RESAMPLES, level: float = LEVEL) -> Interval:
    """The interval of a plain mean (NaN values left out)."""
    values = np.asarray(values, dtype=np.float64)
    units = UnitSet(len(values), key, resamples, level)
    units.add([Part.of(values)])
    return units.intervals()[0]


def rank_bands(boot_stats: np.ndarray, lower_is_better: bool = True, level: float = LEVEL) -> list[tuple[int, int]]:
    """Per model (a column of ``boot_stats``, B x models, one paired resample
    per row) the band of ranks it takes in the middle ``level`` of the
    resamples: (best, worst), 1 = first."""
    x = boot_stats if lower_is_better else -boot_stats
    x = np.where(np.isfinite(x), x, np.inf)
    ranks = x.argsort(axis=1, kind="stable").argsort(axis=1) + 1  # B x models
    alpha = (1.0 - level) / 2.0
    lo = np.floor(np.quantile(ranks, alpha, axis=0, method="lower")).astype(int)
    hi = np.ceil(np.quantile(ranks, 1.0 - alpha, axis=0, method="higher")).astype(int)
    return [(int(a), int(b)) for a, b in zip(lo, hi, strict=True)]
