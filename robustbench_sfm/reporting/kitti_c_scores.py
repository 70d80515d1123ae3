"""RoboDepth's KITTI-C scores, computed as RoboDepth's code computes them
(docs/PROTOCOLS.md §9.2), against its **published** Monodepth2-R18 mono
values, so no baseline run is needed.

Per corruption i of the 18, with abs rel and a1 averaged over severities 1-5:
DEE1 = abs_rel - a1 + 1, DEE2 = DEE1 / 2 (the headline), DEE3 = abs_rel / a1;
CE_i = DEE2_i / DEE2_base,i and mCE = mean CE_i (%);
RCE_i = (DEE2_clean - DEE2_i) / (DEE2_base,clean - DEE2_base,i), RmCE = mean (%);
RR_i = (1 - DEE2_i) / (1 - DEE2_clean), mRR = mean (%).

Rounding, as RoboDepth's `evaluate_kittic.py` does it: each severity's (and
clean's) mean abs rel and a1 are rounded to 3 decimals, the severity average
is the plain mean of those, and every DEE (clean's too) is rounded to 3
decimals before CE / RCE / RR; unrounded, MonoDepth2 scored against itself
gives mCE 99.96. The unrounded values are kept beside (``KittiC.raw``): the
bootstrap intervals are computed on them (a rounded statistic is a step
function of the resample). Named `robodepth_*`, distinct from this project's
`mce_15` / `mrr_15` (15 corruptions, against a baseline model's own run).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from corruptions import KITTI_C_NAMES

from .dee import DEE_OF, dee2, dees_of_means, mean_ce, mean_rce, mean_rr

SEVERITIES = (1.0, 2.0, 3.0, 4.0, 5.0)
#: RoboDepth zoo/CADepth/utils_kittic.py get_scores_monodepth2_mono: (DES1, DES2, DES3), severity-averaged
BASELINE = {
    "clean": (0.238, 0.119, 0.131), "brightness": (0.259, 0.130, 0.140), "dark": (0.561, 0.280, 0.330),
    "fog": (0.311, 0.155, 0.166), "frost": (0.553, 0.277, 0.327), "snow": (1.023, 0.511, 1.058),
    "contrast": (0.373, 0.187, 0.199), "defocus_blur": (0.487, 0.244, 0.271), "glass_blur": (0.484, 0.242, 0.270),
    "motion_blur": (0.433, 0.216, 0.236), "zoom_blur": (0.402, 0.201, 0.221),
    "elastic_transform": (0.258, 0.129, 0.141), "color_quant": (0.386, 0.193, 0.209),
    "gaussian_noise": (0.768, 0.384, 0.551), "impulse_noise": (0.779, 0.389, 0.563),
    "shot_noise": (0.681, 0.340, 0.442), "iso_noise": (0.776, 0.388, 0.557), "pixelate": (0.289, 0.145, 0.158),
    "jpeg_compression": (0.391, 0.196, 0.215),
}
BASELINE_NAME = "MonoDepth2 R18 mono 640x192 (RoboDepth's published values)"


DIGITS = 3  # RoboDepth's round(x, 3) of every mean metric and every DEE


def dee(abs_rel: float, a1: float) -> tuple[float, float, float]:
    d2 = dee2(abs_rel, a1)
    return 2.0 * d2, d2, abs_rel / a1


def dee_as_robodepth(levels: list[tuple[float, float]]) -> tuple[float, float, float]:
    """(DEE1, DEE2, DEE3) of one corruption's (abs_rel, a1) per severity (or
    of clean's one pair) with RoboDepth's rounding: each mean to 3 decimals,
    their plain average, each DEE to 3 decimals (Python's round, as its code)."""
    n = len(levels)
    abs_rel = sum(round(float(a), DIGITS) for a, _ in levels) / n
    a1 = sum(round(float(b), DIGITS) for _, b in levels) / n
    return (round(abs_rel - a1 + 1, DIGITS), round((abs_rel - a1 + 1) / 2, DIGITS),
            round(abs_rel / a1, DIGITS))


def scores(dee2: dict[str, float], clean: float, base: dict = BASELINE, which: int = 2) -> dict:
    """CE / RCE / RR per corruption and mCE / RmCE / mRR (%) from the DEE
    values of the 18 and of clean (``which``: DEE1, DEE2 (the headline) or
    DEE3, against the baseline's same DEE)."""
    i = which - 1
    b_clean = base["clean"][i]
    mine, theirs = [dee2[c] for c in KITTI_C_NAMES], [base[c][i] for c in KITTI_C_NAMES]
    ce = {c: dee2[c] / base[c][i] for c in KITTI_C_NAMES}
    rce = {c: (clean - dee2[c]) / (b_clean - base[c][i]) for c in KITTI_C_NAMES}
    rr = {c: (1.0 - dee2[c]) / (1.0 - clean) for c in KITTI_C_NAMES}
    return {"ce": ce, "rce": rce, "rr": rr, "mce": mean_ce(mine, theirs),
            "rmce": mean_rce(mine, clean, theirs, b_clean), "mrr": mean_rr(mine, clean)}


@dataclass
class KittiC:
    """One model run's KITTI-C scores (None where a card is missing)."""

    dee2: dict = field(default_factory=dict)  # corruption -> DEE2 (severity-averaged)
    dee1: dict = field(default_factory=dict)
    dee3: dict = field(default_factory=dict)
    clean: float | None = None  # clean DEE2
    clean_dee: tuple = ()  # clean (DEE1, DEE2, DEE3)
    mce: float | None = None
    rmce: float | None = None
    mrr: float | None = None
    missing: list = field(default_factory=list)
    sources: list = field(default_factory=list)  # (key, metric): clean abs_rel, a1, then per corruption x severity
    #: the same scores without RoboDepth's rounding (dee2, clean, mce, rmce, mrr): what the intervals rest on
    raw: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return not self.missing


def interval_functions(which: int = 2) -> dict:
    """aggregate -> f(*means of KittiC.sources) (for intervals, reporting/evidence.py), on DEE ``which``."""
    n, s, i = len(KITTI_C_NAMES), len(SEVERITIES), which - 1
    b, b_clean = [BASELINE[c][i] for c in KITTI_C_NAMES], BASELINE["clean"][i]

    # KittiC.sources: clean's (abs_rel, a1) first, then the corruptions'
    def mce(*m):
        return mean_ce(dees_of_means(m[2:], n, s, which), b)

    def mrr(*m):
        return mean_rr(dees_of_means(m[2:], n, s, which), DEE_OF[which](m[0], m[1]))

    def rmce(*m):
        return mean_rce(dees_of_means(m[2:], n, s, which), DEE_OF[which](m[0], m[1]), b, b_clean)

    return {"robodepth_mce": mce, "robodepth_mrr": mrr, "robodepth_rmce": rmce}


#: what RoboDepth's table was measured on: KITTI's Eigen test split (697 images, Monodepth2's evaluation)
#: with the baseline at 640x192
COMPARABLE = {"dataset_kind": "kitti", "protocol": "kitti_eigen", "model_input_size": "192x640", "n_images": 697}
NOT_COMPARABLE = "not comparable with RoboDepth's table"


def not_comparable(cards: pd.DataFrame) -> str | None:
    """Why a run's RoboDepth scores cannot stand beside RoboDepth's table
    (None when they can): other data than KITTI's Eigen test split, another
    protocol, fewer images, or a model of another input size than the baseline's."""
    def values(col):
        return sorted({str(v) for v in cards[col].dropna()}) if col in cards else []

    reasons = []
    for col, what in (("dataset_kind", "data"), ("protocol", "protocol"), ("model_input_size", "model input")):
        got = values(col)
        if got and got != [COMPARABLE[col]]:
            reasons.append(f"{what} {', '.join(got)} (RoboDepth: {COMPARABLE[col]})")
    n = int(cards["n_images"].max()) if "n_images" in cards and cards["n_images"].notna().any() else 0
    if n < COMPARABLE["n_images"]:
        reasons.append(f"{n} images (RoboDepth: the Eigen split's {COMPARABLE['n_images']})")
    return "; ".join(reasons) or None


def kitti_c(cards: pd.DataFrame) -> KittiC:
    """The scores of one model run's cards (one dataset, split and image set)."""
    out = KittiC()
    if not {"abs_rel", "a1"} <= set(cards.columns):
        out.missing = ["abs_rel / a1"]
        return out
    raw_dee2: dict = {}
    clean = cards[cards["perturbation"] == "clean"]
    if len(clean):
        r = clean.iloc[0]
        out.clean_dee = dee_as_robodepth([(r["abs_rel"], r["a1"])])
        out.clean = out.clean_dee[1]
        out.raw["clean"] = dee(float(r["abs_rel"]), float(r["a1"]))[1]
        out.sources += [(r.get("key"), "abs_rel"), (r.get("key"), "a1")]
    else:
        out.missing.append("clean")
    for name in KITTI_C_NAMES:
        g = cards[(cards["perturbation"] == name) & cards["level"].isin(SEVERITIES)].sort_values("level")
        g = g.drop_duplicates("level")
        if len(g) != len(SEVERITIES):
            have = set(g["level"])
            out.missing += [f"{name}@{v:g}" for v in SEVERITIES if v not in have]
            continue
        out.dee1[name], out.dee2[name], out.dee3[name] = dee_as_robodepth(list(zip(g["abs_rel"], g["a1"],
                                                                                   strict=True)))
        raw_dee2[name] = dee(float(g["abs_rel"].mean()), float(g["a1"].mean()))[1]
        out.sources += [(k, m) for k in g.get("key", [None] * len(g)) for m in ("abs_rel", "a1")]
    out.raw["dee2"] = raw_dee2
    if not out.missing:
        sc = scores(out.dee2, out.clean)
        out.mce, out.rmce, out.mrr = sc["mce"], sc["rmce"], sc["mrr"]
        raw = scores(raw_dee2, out.raw["clean"])
        out.raw.update(mce=raw["mce"], rmce=raw["rmce"], mrr=raw["mrr"])
    return out
