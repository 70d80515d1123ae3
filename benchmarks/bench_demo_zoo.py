"""The demo zoo's quality table: each bundled model's cached demo checkpoint
(trained first when missing, with its training time) scored on the synthetic
test split, beside a constant median-scaled depth (the floor a model must beat).

    python benchmarks/bench_demo_zoo.py [--models monodepth2,tt_deit] [--limit N]

Columns: abs rel, RMSE, a1 on the clean test split; for learned-K models
the fx / cx % errors of their predicted K (GT: the synthetic camera).
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

import robustbench_sfm as rb
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.measure.depth_scoring import protocol_of
from robustbench_sfm.models.zoo import FAMILIES
from robustbench_sfm.training.demo_zoo import demo_checkpoint, demo_path

ALL = [n for f in FAMILIES for n in (f, f"{f}_k")]


def constant_depth_baseline(limit):
    ds = open_dataset("synthetic", "test")
    proto = protocol_of(ds)
    n = len(ds) if limit is None else min(limit, len(ds))
    rows = [proto.per_image(ds[i].depth_gt[0].numpy(), np.full(ds[i].depth_gt.shape[1:], 10.0, np.float32))[0]
            for i in range(n)]
    arr = np.array(rows)
    return float(np.nanmean(arr[:, 0])), float(np.nanmean(arr[:, 2]))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default=",".join(ALL))
    ap.add_argument("--limit", type=int, default=None)
    args = ap.parse_args()
    abs_rel, rmse = constant_depth_baseline(args.limit)
    lines = ["| model | train s | abs rel | RMSE | a1 | fx err % | cx err % |", "|---|---|---|---|---|---|---|",
             f"| constant depth (median-scaled) | – | {abs_rel:.3f} | {rmse:.3f} | – | – | – |"]
    with tempfile.TemporaryDirectory() as results:
        for name in args.models.split(","):
            t = time.perf_counter()
            had = demo_path(name).exists()
            demo_checkpoint(name)
            train_s = "cached" if had else f"{time.perf_counter() - t:.0f}"
            df = rb.benchmark(name, "clean", limit=args.limit, results=results, progress=False)
            row = df.iloc[0]
            k = (f"{row['fx_err']:+.1f} | {row['cx_err']:+.1f}" if "fx_err" in df and not np.isnan(row["fx_err"])
                 else "– | –")
            lines.append(f"| {name} | {train_s} | {row['abs_rel']:.3f} | {row['rmse']:.3f} | {row['a1']:.3f} | {k} |")
            print(lines[-1], flush=True)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
