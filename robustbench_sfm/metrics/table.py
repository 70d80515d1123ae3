"""Every number rbsfm reports, declared once: its unit, which direction is
better, the CI gate's default tolerance rule and its display label.

Read by the gate (which metrics it compares, and how), by the Markdown /
CSV / LaTeX tables (the best value of a column is bold) and by the
leaderboard page (column titles, the best cell). Metrics without a
tolerance (timings, sizes, energy) are machine-dependent or not
measurements of robustness: shown, never gated.
"""
from __future__ import annotations

from dataclasses import dataclass

from .intrinsics import K_TERMS

LOWER, HIGHER, CLOSER_TO_ZERO, NEITHER = "lower", "higher", "closer_to_zero", "neither"


@dataclass(frozen=True)
class Metric:
    name: str
    label: str  # as a column or a legend shows it
    unit: str  # m, %, °/100 m, fps, J, MACs, MB, M, "" (a ratio or a fraction)
    better: str  # lower | higher | closer_to_zero (signed % errors) | neither (not ranked)
    tolerance_mode: str | None = None  # the gate's default rule: rel (x |baseline|) | abs; None: not gated
    tolerance: float | None = None
    aggregate: bool = False  # an aggregate over cards (reporting/aggregates.py), not a card metric
    made_of: str | None = None  # an aggregate's perturbation kind (corruption | attack): the gate scopes rules by it
    #: an aggregate a baseline holds (absolute robustness). mRR (relative to the model's own clean score: a
    #: better clean card lowers it) and the mCEs (relative to another model) are reported, not held.
    in_baseline: bool = False

    @property
    def gated(self) -> bool:
        return self.tolerance is not None

    def describe(self) -> str:
        """'RMSE (m), lower is better' for a column title."""
        unit = f" ({self.unit})" if self.unit else ""
        how = {LOWER: "lower is better", HIGHER: "higher is better", CLOSER_TO_ZERO: "closer to 0 is better"}
        return f"{self.label}{unit}" + (f", {how[self.better]}" if self.better in how else "")


def _depth(name, label, unit, better=LOWER, mode="rel", tol=0.02) -> Metric:
    return Metric(name, label, unit, better, mode, tol)



METRICS: dict[str, Metric] = {m.name: m for m in (
    # depth (Eigen protocol, per image then averaged): errors 2 % relative, accuracies 0.005 absolute
    _depth("abs_rel", "abs rel", ""), _depth("sq_rel", "sq rel", "m"), _depth("rmse", "RMSE", "m"),
    _depth("rmse_log", "RMSE log", ""),
    *(_depth(f"a{i}", f"δ<1.25^{i}" if i > 1 else "δ<1.25", "", HIGHER, "abs", 0.005) for i in (1, 2, 3)),
    # pose (KITTI devkit over the chained trajectory; SfMLearner 5-frame ATE): 5 % relative
    _depth("t_err", "t_err", "%", tol=0.05), _depth("r_err", "r_err", "°/100 m", tol=0.05),
    _depth("ate", "ATE", "m", tol=0.05), _depth("ate_std", "ATE std", "m", tol=0.05),
    # intrinsics, % of the true value: 0.5 percentage points
    *(Metric(f"{k}_err", f"{k} error", "%", CLOSER_TO_ZERO, "abs", 0.5) for k in K_TERMS),
    *(Metric(f"{k}_abs_err", f"|{k}| error", "%", LOWER, "abs", 0.5) for k in K_TERMS),
    # aggregates over a model run's cards
    Metric("mu_rmse_natural", "µRMSE natural", "m", LOWER, "rel", 0.02, True, "corruption", True),
    Metric("mu_rmse_flip_h", "µRMSE flip H", "m", LOWER, "rel", 0.02, True, "attack", True),
    Metric("mu_rmse_flip_v", "µRMSE flip V", "m", LOWER, "rel", 0.02, True, "attack", True),
    Metric("pgd_auc", "PGD AUC", "m·eps", LOWER, "rel", 0.02, True, "attack", True),
    Metric("t_err_natural", "t_err natural", "%", LOWER, "rel", 0.05, True, "corruption", True),
    Metric("mrr_15", "mRR-15", "%", HIGHER, "abs", 0.5, True, "corruption"),
    Metric("mce_15", "mCE-15", "%", LOWER, "abs", 0.5, True, "corruption"),
    # RoboDepth's KITTI-C scores (18 corruptions, against its published Monodepth2-R18; reporting/kitti_c_scores.py)
    Metric("dee2", "DEE2", "", LOWER, "abs", 0.005, True),
    Metric("robodepth_mce", "mCE (RoboDepth)", "%", LOWER, "abs", 0.5, True),
    Metric("robodepth_mrr", "mRR (RoboDepth)", "%", HIGHER, "abs", 0.5, True),
    # efficiency (machine-dependent: shown, never gated)
    *(Metric(f"fps_{net}_b{b}", f"fps {net} (batch {b})", "fps", HIGHER) for net in ("depth", "pose") for b in (1, 8)),
    *(Metric(f"j_per_frame_{net}", f"J/frame {net}", "J", LOWER) for net in ("depth", "pose")),
    *(Metric(f"macs_{net}", f"MACs {net}", "MACs", LOWER) for net in ("depth", "pose")),
    *(Metric(f"params_{net}", f"parameters {net}", "", NEITHER) for net in ("depth", "pose")),
    Metric("peak_memory_mb", "peak memory", "MB", LOWER),
)}


def _stability_twin(m: Metric) -> Metric:
    """The label-free twin of a card metric: the same number against the model's own clean prediction
    (measure/reference.py), its own name, the same unit, direction and tolerance."""
    from dataclasses import replace

    label = m.label.replace("δ<", "δ-agreement<") if m.name[:1] == "a" and m.name[1:].isdigit() \
        else f"stability {m.label}"
    return replace(m, name=f"stability_{m.name}", label=label)


#: every depth, pose and K metric has a label-free twin (stability_abs_rel, ..., stability_t_err, ...)
METRICS.update({t.name: t for t in (_stability_twin(m) for m in list(METRICS.values())
                                    if m.gated and not m.aggregate)})


def metric(name: str) -> Metric | None:
    return METRICS.get(name)


#: keys of the papers' published figures (reporting/published.json) that are not card metrics or aggregates
FIGURE_LABELS = {"clean": "clean RMSE (m)", "pgd@4": "PGD ε 4 RMSE (m)", "pgd@16": "PGD ε 16 RMSE (m)",
                 "t_err_09": "t_err seq 09 (%)", "t_err_10": "t_err seq 10 (%)", "fps_depth": "fps depth",
                 "mrr_18": "mRR (RoboDepth, 18)"}


def label(key: str) -> str:
    """How a column named by a metric or figure key is shown (the key itself when neither knows it)."""
    m = METRICS.get(key)
    return m.label if m else FIGURE_LABELS.get(key, key)


def aggregate_kinds() -> dict[str, str]:
    """aggregate -> the perturbation kind it is made of."""
    return {n: m.made_of for n, m in METRICS.items() if m.aggregate and m.made_of}


def baseline_aggregates() -> tuple[str, ...]:
    """The aggregates a CI baseline holds and the gate compares."""
    return tuple(n for n, m in METRICS.items() if m.in_baseline)


def gated() -> dict[str, Metric]:
    """The metrics the gate compares."""
    return {n: m for n, m in METRICS.items() if m.gated}


def better(name: str | None) -> str:
    """Which direction is better for a metric name (NEITHER when unknown)."""
    m = METRICS.get(name) if name else None
    return m.better if m else NEITHER
