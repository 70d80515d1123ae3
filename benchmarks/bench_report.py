"""Rendering time of `rbsfm report` for a leaderboard: N models (default 20)
x every suite (clean, the 15 corruptions at severities 1-5, PGD and pgd_gt at
7 eps, 6 flips, efficiency) as synthetic cards, one dataset.

    python benchmarks/bench_report.py [--models 20]
"""
from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from robustbench_sfm import cards
from robustbench_sfm import results as R
from robustbench_sfm.reporting.report import render_report
from robustbench_sfm.suites import get_suite


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", type=int, default=20)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    perts = list(get_suite("corruptions-full").perturbations) + [
        p for p in get_suite("all").perturbations if p.kind in ("attack", "efficiency")]
    with tempfile.TemporaryDirectory() as root:
        t = time.perf_counter()
        n = 0
        for m in range(args.models):
            for p in perts:
                base = 4 + m * 0.1
                metrics = ({"fps_depth_b1": 50.0 + m, "params_depth": 1e6, "params_pose": 1e6, "macs_depth": 1e9}
                           if p.kind == "efficiency" else
                           {"rmse": base + rng.random() * (p.level or 0), "abs_rel": 0.1 + 0.01 * rng.random(),
                            "a1": 0.8 + 0.1 * rng.random()})
                R.write_card(cards.make_card(
                    model={"name": f"model{m:02d}", "weights_sha256": f"{m:064x}", "weights": "checkpoint"},
                    dataset={"name": "synthetic@v1@96x320", "split": "test", "kind": "synthetic", "size": [96, 320]},
                    perturbation=p.as_card(), protocol={"name": "kitti_eigen", "version": "1"}, seed=0,
                    metrics=metrics, n_images=697, suite={"name": "all", "version": "3"}), root + "/r")
                n += 1
        print(f"{n} cards written in {time.perf_counter() - t:.1f} s")
        t = time.perf_counter()
        files = render_report(root + "/r", root + "/out")
        print(f"| models | cards | files | render s |\n|---|---|---|---|\n"
              f"| {args.models} | {n} | {len(files)} | {time.perf_counter() - t:.1f} |")


if __name__ == "__main__":
    main()
