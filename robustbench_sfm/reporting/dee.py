"""The depth estimation error (DEE) and the scores made of it, once, for both users: RoboDepth's
KITTI-C scores (kitti_c_scores.py: 18 corruptions against its published Monodepth2) and this
project's mCE-15 / mRR-15 (aggregates.py: 15 corruptions against a baseline model's own run).

DEE1 = abs_rel - a1 + 1, DEE2 = DEE1 / 2 (the headline), DEE3 = abs_rel / a1, of abs rel and
delta < 1.25 averaged over a corruption's severities. Every function here is vectorised: any
value may be an array (bootstrap replicates, reporting/evidence.py).
"""
from __future__ import annotations

from collections.abc import Sequence


def dee2(abs_rel, a1):
    """DEE2 from (severity-averaged) abs rel and delta < 1.25."""
    return (abs_rel - a1 + 1.0) / 2.0


#: DEE1, DEE2, DEE3 of (abs_rel, a1)
DEE_OF = {1: lambda a, b: a - b + 1.0, 2: dee2, 3: lambda a, b: a / b}


def dee_of_means(*means, which: int = 2):
    """A DEE (DEE2 by default) from the (abs_rel, a1) means of one corruption's severities, interleaved."""
    n = len(means) // 2
    return DEE_OF[which](sum(means[0::2]) / n, sum(means[1::2]) / n)


def dees_of_means(means: Sequence, n_corr: int, n_sev: int, which: int = 2) -> list:
    """The DEE of each of ``n_corr`` corruptions from their means, corruption-major: per corruption
    its ``n_sev`` severities' (abs_rel, a1) pairs, interleaved (the order of a run's DEE sources)."""
    block = 2 * n_sev
    return [dee_of_means(*means[block * c: block * (c + 1)], which=which) for c in range(n_corr)]


def mean_ce(dees: Sequence, base: Sequence) -> float:
    """mCE (%): the mean over corruptions of DEE_i / DEE_base,i (the same corruptions, in one order)."""
    return 100.0 * sum(a / b for a, b in zip(dees, base, strict=True)) / len(dees)


def mean_rr(dees: Sequence, clean) -> float:
    """mRR (%): the mean over corruptions of (1 - DEE_i) / (1 - DEE_clean)."""
    return 100.0 * sum((1.0 - x) / (1.0 - clean) for x in dees) / len(dees)


def mean_rce(dees: Sequence, clean, base: Sequence, base_clean) -> float:
    """RmCE (%): the mean over corruptions of (DEE_clean - DEE_i) / (DEE_base,clean - DEE_base,i)."""
    return 100.0 * sum((clean - x) / (base_clean - y) for x, y in zip(dees, base, strict=True)) / len(dees)
