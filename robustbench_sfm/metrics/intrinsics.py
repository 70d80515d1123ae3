"""Intrinsics percentage errors (CCIS Table 6): 100 (pred - gt) / gt per term."""
from __future__ import annotations

import numpy as np

#: the terms of K that are scored, and where each sits in the 3x3 matrix (the one home of both)
K_TERMS = {"fx": (0, 0), "cx": (0, 2), "fy": (1, 1), "cy": (1, 2)}
INTRINSIC_TERMS = tuple(K_TERMS)


def k_percent_errors(gt_K: np.ndarray, pred_K: np.ndarray) -> dict[str, np.ndarray]:
    """Per matrix, 100 (pred - gt) / gt of each term (Bx3x3 arrays, float64): term -> B values."""
    return {name: 100.0 * (pred_K[:, r, c] - gt_K[:, r, c]) / gt_K[:, r, c] for name, (r, c) in K_TERMS.items()}


def intrinsics_errors(gt_K, pred_K) -> dict[str, float]:
    """Mean signed % error of fx, cx, fy, cy over a batch of 3x3 matrices
    (both at the same resolution). Also reports the mean absolute % error."""
    g = np.asarray(gt_K.detach().cpu().numpy() if hasattr(gt_K, "detach") else gt_K, dtype=np.float64)
    p = np.asarray(pred_K.detach().cpu().numpy() if hasattr(pred_K, "detach") else pred_K, dtype=np.float64)
    g, p = g.reshape(-1, 3, 3), p.reshape(-1, 3, 3)
    if len(g) == 1 and len(p) > 1:
        g = np.repeat(g, len(p), axis=0)
    if g.shape != p.shape:
        raise ValueError(f"gt_K has {len(g)} matrices but pred_K has {len(p)}")
    out = {}
    for name, e in k_percent_errors(g, p).items():
        out[f"{name}_err"] = float(e.mean())
        out[f"{name}_abs_err"] = float(np.abs(e).mean())
    return out
