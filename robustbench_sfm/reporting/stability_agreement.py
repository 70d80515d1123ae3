"""Does label-free robustness rank models as ground truth does? (docs/PROTOCOLS.md §13.3)

A stability number (measure/reference.py) is only worth reading on footage without labels if, where
labels exist, it orders models the way the error against ground truth does. For every model with both
kinds of corruption cards on one split and one set of images: its ground-truth robustness is the mean,
over the 15 corruptions at severity 5, of the per-image increase of a metric over its clean value (how
much worse the corruptions make it); its label-free robustness is the mean, over the same 15, of the
per-image stability twin of that metric (how far the corruptions move its depth from its own clean
depth). The headline metric is abs rel: relative on both sides, as the stability numbers are (a
monocular model's depth is compared at its clean prediction's median), where the RMSE increase is in
metres and stability RMSE in units of the median depth. The agreement is
Spearman's rank correlation of the two across the models, with a percentile interval from resampling the
images (the same draw for every card, so the two rankings are resampled together). Models are the units
of the correlation and few, so the interval says how sure the images make it, not how it generalises to
other models.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cards import per_image
from .intervals import LEVEL, resample_counts

SEVERITY = 5.0


@dataclass
class Agreement:
    metric: str
    rho: float  # Spearman's rank correlation of the two robustness measures across the models
    lo: float
    hi: float
    models: list  # (model, ground-truth robustness, label-free robustness)
    n_images: int
    resamples: int

    @property
    def resolved(self) -> bool:
        """Positive with the whole interval above 0."""
        return self.lo > 0

    def text(self) -> str:
        return (f"{self.metric}: Spearman ρ = {self.rho:.3f} [{self.lo:.3f}, {self.hi:.3f}] over "
                f"{len(self.models)} models on {self.n_images} images ({int(LEVEL * 100)} % percentile interval, "
                f"{self.resamples} resamples of the images)")


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks along the last axis (average ranks for ties)."""
    order = np.argsort(x, axis=-1, kind="stable")
    ranks = np.empty_like(x, dtype=float)
    np.put_along_axis(ranks, order, np.arange(x.shape[-1], dtype=float)[None].repeat(len(x), 0)
                      if x.ndim == 2 else np.arange(x.shape[-1], dtype=float), axis=-1)
    return ranks


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Spearman's ρ along the last axis (rows of a and b: replicates)."""
    ra, rb = _ranks(np.atleast_2d(a)), _ranks(np.atleast_2d(b))
    ra -= ra.mean(axis=-1, keepdims=True)
    rb -= rb.mean(axis=-1, keepdims=True)
    return (ra * rb).sum(-1) / np.sqrt((ra ** 2).sum(-1) * (rb ** 2).sum(-1))


def _per_model(cards: list[dict], corruptions, metric: str) -> dict:
    """model -> {'gt': per-image increase of ``metric`` (mean over the corruptions), 'lf': per-image
    stability twin}, for the models with every card of both kinds on one set of images."""
    from ..measure.reference import CLEAN_PREDICTION, of_card

    by: dict = {}
    for c in cards:
        p = c["perturbation"]
        if p["name"] != "clean" and (p["name"] not in corruptions or p.get("level") != SEVERITY):
            continue
        model = (c["model"]["name"], c["model"].get("weights_sha256"))
        ref = "lf" if of_card(c) == CLEAN_PREDICTION else "gt"
        ids = (c.get("per_image") or {}).get("ids_sha256")
        by.setdefault((model, ids), {}).setdefault(ref, {})[p["name"]] = c
    out = {}
    for (model, _), kinds in by.items():
        gt, lf = kinds.get("gt", {}), kinds.get("lf", {})
        if "clean" not in gt or not all(n in gt and n in lf for n in corruptions):
            continue
        clean = per_image(gt["clean"], metric)
        out[model] = {"gt": np.mean([per_image(gt[n], metric) - clean for n in corruptions], axis=0),
                      "lf": np.mean([per_image(lf[n], f"stability_{metric}") for n in corruptions], axis=0)}
    return out


def rank_agreement(cards: list[dict], metric: str = "abs_rel", resamples: int = 2000) -> Agreement | None:
    """The agreement of the two rankings by ``metric`` (abs_rel, rmse: lower is better on both sides), or
    None with fewer than three models that have both."""
    from corruptions import NAMES

    per = _per_model(cards, NAMES, metric)
    if len(per) < 3 or len({len(v["gt"]) for v in per.values()}) != 1:
        return None
    names = sorted(per)
    gt = np.stack([per[m]["gt"] for m in names])  # models x images
    lf = np.stack([per[m]["lf"] for m in names])
    keep = np.isfinite(gt).all(0) & np.isfinite(lf).all(0)
    gt, lf = gt[:, keep], lf[:, keep]
    n = gt.shape[1]
    rho = float(spearman(gt.mean(1), lf.mean(1))[0])
    w = resample_counts(n, "stability-agreement", resamples)  # B x n image counts, the same for every card
    boot = spearman((w @ gt.T) / n, (w @ lf.T) / n)
    lo, hi = np.nanquantile(boot, [(1 - LEVEL) / 2, (1 + LEVEL) / 2])
    models = [(f"{m[0]} ({str(m[1])[:8]})", float(g), float(s)) for m, g, s in zip(names, gt.mean(1), lf.mean(1),
                                                                                     strict=True)]
    return Agreement(metric, rho, float(lo), float(hi), models, n, resamples)
