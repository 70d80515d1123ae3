"""KITTI odometry devkit t_err / r_err (evaluate_odometry.cpp), and pose chaining.

Faithful to the devkit: path length from GT only; segments of 100..800 m
starting every 10 frames; ``last`` = first index whose distance exceeds
``dist[first] + length`` (strict); E = (EST_first^-1 EST_last)^-1 (GT_first^-1
GT_last); scores are means over all segments of all lengths. A trajectory
shorter than 100 m has no segment and scores NaN (the Python port's 0 would
read as a perfect result).

Monocular models recover poses only up to scale, so the caller chooses an
alignment, recorded with the number: 'none', 'scale' (least squares on
positions, s = <gt, pred> / <pred, pred>) or '7dof' (Umeyama Sim(3)).
"""
from __future__ import annotations

import math

import numpy as np

SEGMENT_LENGTHS = (100, 200, 300, 400, 500, 600, 700, 800)
STEP_FRAMES = 10
ALIGNMENTS = ("none", "scale", "7dof")


def as_pose_array(poses, what: str = "poses") -> np.ndarray:
    """Nx4x4 float64 from Nx4x4, Nx3x4 or Nx12 (KITTI text rows)."""
    p = np.asarray(poses.detach().cpu().numpy() if hasattr(poses, "detach") else poses, dtype=np.float64)
    if p.ndim == 2 and p.shape[1] == 12:
        p = p.reshape(-1, 3, 4)
    if p.ndim != 3 or p.shape[1:] not in ((3, 4), (4, 4)):
        raise ValueError(f"{what}: expected Nx4x4, Nx3x4 or Nx12 poses, got shape {p.shape}")
    if p.shape[1] == 3:
        bottom = np.tile(np.array([0, 0, 0, 1.0]), (p.shape[0], 1, 1))
        p = np.concatenate([p, bottom], axis=1)
    return p


def trajectory_distances(poses: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _last_frame(dist: np.ndarray, first: int, length: float) -> int:
    idx = np.nonzero(dist[first:] > dist[first] + length)[0]
    return int(first + idx[0]) if idx.size else -1


def _rotation_error(e: np.ndarray) -> float:
    d = 0.5 * (e[0, 0] + e[1, 1] + e[2, 2] - 1.0)
    return math.acos(max(min(d, 1.0), -1.0))


def align_trajectory(gt: np.ndarray, pred: np.ndarray, mode: str) -> np.ndarray:
    """Return pred aligned to gt ('none', 'scale' or '7dof'), both Nx4x4."""
    if mode == "none":
        return pred
    x, y = pred[:, :3, 3], gt[:, :3, 3]
    if mode == "scale":
        denom = float(np.sum(x * x))
        s = float(np.sum(x * y)) / denom if denom > 0 else 1.0
        out = pred.copy()
        out[:, :3, 3] *= s
        return out
    if mode == "7dof":
        mx, my = x.mean(0), y.mean(0)
        xc, yc = x - mx, y - my
        cov = yc.T @ xc / len(x)
        u, d, vt = np.linalg.svd(cov)
        s_fix = np.eye(3)
        if np.linalg.det(u) * np.linalg.det(vt) < 0:
            s_fix[2, 2] = -1
        r = u @ s_fix @ vt
        var = np.mean(np.sum(xc**2, axis=1))
        c = float(np.trace(np.diag(d) @ s_fix) / var) if var > 0 else 1.0
        t = my - c * r @ mx
        out = pred.copy()
        out[:, :3, :3] = r @ pred[:, :3, :3]
        out[:, :3, 3] = (c * (r @ x.T)).T + t
        return out
    raise ValueError(f"alignment: expected one of {ALIGNMENTS}, got {mode!r}")


def odometry_segment_errors(gt_poses, pred_poses) -> np.ndarray:
    """Kx5 array of (first, r_err/len [rad/m], t_err/len [1], len [m], speed [m/s])."""
    gt, pred = as_pose_array(gt_poses, "gt_poses"), as_pose_array(pred_poses, "pred_poses")
    if gt.shape != pred.shape:
        raise ValueError(f"gt_poses has {len(gt)} poses but pred_poses has {len(pred)}")
    dist = trajectory_distances(gt)
    rows = []
    for first in range(0, len(gt), STEP_FRAMES):
        for length in SEGMENT_LENGTHS:
            last = _last_frame(dist, first, length)
            if last == -1:
                continue
            delta_gt = np.linalg.inv(gt[first]) @ gt[last]
            delta_est = np.linalg.inv(pred[first]) @ pred[last]
            err = np.linalg.inv(delta_est) @ delta_gt
            r = _rotation_error(err)
            t = float(np.linalg.norm(err[:3, 3]))
            n_frames = last - first + 1
            rows.append((first, r / length, t / length, length, length / (0.1 * n_frames)))
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def kitti_odometry_errors(gt_poses, pred_poses, *, alignment: str = "none", segments: bool = False) -> dict:
    """Devkit t_err (%) and r_err (deg / 100 m) of camera-to-world trajectories.

    Poses are Nx4x4 (or Nx3x4 / Nx12) camera-to-world; both are first
    re-expressed relative to their frame 0, then ``pred`` is aligned to ``gt``.
    """
    gt, pred = as_pose_array(gt_poses, "gt_poses"), as_pose_array(pred_poses, "pred_poses")
    if gt.shape != pred.shape:
        raise ValueError(f"gt_poses has {len(gt)} poses but pred_poses has {len(pred)}")
    gt = np.linalg.inv(gt[0]) @ gt
    pred = np.linalg.inv(pred[0]) @ pred
    pred = align_trajectory(gt, pred, alignment)
    seg = odometry_segment_errors(gt, pred)
    extra = {"per_segment": seg} if segments else {}  # the Kx5 rows the means are taken over
    if len(seg) == 0:
        return {"t_err": float("nan"), "r_err": float("nan"), "segments": 0, "alignment": alignment, **extra}
    return {
        "t_err": float(100.0 * seg[:, 2].mean()),
        "r_err": float(100.0 * 180.0 / math.pi * seg[:, 1].mean()),
        "segments": int(len(seg)),
        "alignment": alignment,
        **extra,
    }


def chain_relative_poses(relative) -> np.ndarray:
    """Camera-to-world trajectory from relative poses T_t = T_{t+1 <- t}.

    Each T_t maps points of frame t into frame t+1 (the adapter's
    ``pose(target=I_t, source=I_{t+1})``); P_0 = I, P_{t+1} = P_t T_t^-1.
    """
    rel = as_pose_array(relative, "relative poses")
    out = np.empty((len(rel) + 1, 4, 4))
    out[0] = np.eye(4)
    for i, t in enumerate(rel):
        out[i + 1] = out[i] @ np.linalg.inv(t)
    return out


def five_frame_ate(gt_poses, pred_relative, *, snippets: bool = False) -> dict:
    """SfMLearner / Monodepth2 `evaluate_pose.py` "ATE" (docs/PROTOCOLS.md §6.2), labelled
    as that metric: for every start i, the up-to-5-point snippet of cumulated
    relative poses (identity first), scale-aligned to the GT snippet,
    sqrt(sum |s pred - gt|^2) / n points. gt_poses: Nx4x4 camera-to-world;
    pred_relative: (N-1) T_t = T_{t+1 <- t}. Mean and std over snippets."""
    gt = as_pose_array(gt_poses, "gt_poses")
    rel = as_pose_array(pred_relative, "pred_relative")
    if len(rel) != len(gt) - 1:
        raise ValueError(f"{len(gt)} GT poses need {len(gt) - 1} relative poses, got {len(rel)}")
    gt_local = np.linalg.inv(gt[1:]) @ gt[:-1]  # (G_{i-1}^-1 G_i)^-1: the prediction's direction

    def xyz(snippet):
        m, pts = np.eye(4), [np.zeros(3)]
        for t in snippet:
            m = m @ t
            pts.append(m[:3, 3])
        return np.array(pts)

    errs = []
    for i in range(len(gt) - 1):
        g, p = xyz(gt_local[i : i + 4]), xyz(rel[i : i + 4])
        p = p + (g[0] - p[0])
        denom = float(np.sum(p**2))
        s = float(np.sum(g * p)) / denom if denom > 0 else 1.0
        errs.append(float(np.sqrt(np.sum((p * s - g) ** 2)) / len(g)))
    extra = {"per_snippet": np.array(errs)} if snippets else {}  # the values the mean and std are taken over
    if not errs:
        return {"ate": float("nan"), "ate_std": float("nan"), **extra}
    return {"ate": float(np.mean(errs)), "ate_std": float(np.std(errs)), **extra}


def pooled_odometry_errors(trajectories, *, alignment: str = "scale", segments: bool = False) -> dict:
    """Devkit t_err / r_err over several (gt, pred) camera-to-world
    trajectories, segments pooled over all of them as the devkit does; each
    trajectory is aligned on its own. ``segments``: also each trajectory's
    segment rows (odometry_segment_errors) as `per_segment`, a list."""
    t_sum = r_sum = 0.0
    n = 0
    rows = []
    for gt, pred in trajectories:
        res = kitti_odometry_errors(gt, pred, alignment=alignment, segments=segments)
        rows.append(res.get("per_segment"))
        if res["segments"]:
            t_sum += res["t_err"] * res["segments"]
            r_sum += res["r_err"] * res["segments"]
            n += res["segments"]
    extra = {"per_segment": rows} if segments else {}
    if not n:
        return {"t_err": float("nan"), "r_err": float("nan"), "segments": 0, **extra}
    return {"t_err": t_sum / n, "r_err": r_sum / n, "segments": n, **extra}
