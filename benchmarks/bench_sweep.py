"""The same small sweep on each executor, side by side in one run:

- local: in-process, one card after another (torch's default threads);
- --jobs 2: two worker processes (one thread each);
- ray: a local Ray instance with 2 CPUs, one CPU per job;

then Ray's scheduling overhead per job (empty tasks), and whether the three
wrote the same cards (metric values of every card compared).

The sweep: monodepth2 and tt_deit (demo checkpoints, trained first if
missing) x (clean + the 15 corruptions at severity 1) on the first
--limit synthetic test images: 32 cards. Local runs with torch's default
threads and the workers with one each, so transformer metrics may differ in
the last float digits (reduction order); with equal --threads they are equal.

    python benchmarks/bench_sweep.py [--limit 64] [--empty 200]
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time

from robustbench_sfm import results as R
from robustbench_sfm.harness.plan import plan_run
from robustbench_sfm.harness.runner import run_plans
from robustbench_sfm.options import ExecutionOptions
from robustbench_sfm.suites import get_suite, with_levels
from robustbench_sfm.training.demo_zoo import demo_checkpoint

MODELS = ("monodepth2", "tt_deit")


def sweep(results: str, limit: int, executor: str, jobs: int) -> float:
    suite = with_levels(get_suite("corruptions"), "1")
    t = time.perf_counter()
    local = executor == "local" and jobs == 1
    plans = [plan_run(m, suite, limit=limit, results=results, progress=False,
                      plan_device="cpu" if not local else None) for m in MODELS]
    run_plans(plans, ExecutionOptions(executor=executor, jobs=jobs), progress=False)
    return time.perf_counter() - t


def metrics_of(results: str) -> dict:
    return {c["key"]: c["metrics"] for c in R.load_cards_list(results)}


def max_rel_diff(a: dict, b: dict) -> float:
    worst = 0.0
    for key in a:
        for name, va in a[key].items():
            vb = b[key][name]
            if isinstance(va, float) and isinstance(vb, float) and not (math.isnan(va) and math.isnan(vb)):
                worst = max(worst, abs(va - vb) / max(abs(va), 1e-12))
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--limit", type=int, default=64)
    ap.add_argument("--empty", type=int, default=200, help="empty Ray tasks for the overhead figure")
    args = ap.parse_args()
    import ray

    for m in MODELS:
        demo_checkpoint(m)  # trained once before anything is timed
    with tempfile.TemporaryDirectory() as root:
        walls = {}
        walls["local"] = sweep(f"{root}/local", args.limit, "local", 1)
        walls["--jobs 2"] = sweep(f"{root}/jobs2", args.limit, "local", 2)
        t = time.perf_counter()
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        ray_init = time.perf_counter() - t
        walls["ray"] = sweep(f"{root}/ray", args.limit, "ray", 1)

        @ray.remote(num_cpus=1)
        def empty():
            return None

        ray.get([empty.remote() for _ in range(8)])  # workers started
        t = time.perf_counter()
        ray.get([empty.remote() for _ in range(args.empty)])
        per_task = (time.perf_counter() - t) / args.empty
        ray.shutdown()

        ref = metrics_of(f"{root}/local")
        n = len(ref)
        print(f"sweep: {len(MODELS)} models x 16 cards, {args.limit} images each ({n} cards)\n")
        print("| executor | wall s | s / card | vs local | cards equal to local (max rel. diff) |")
        print("|---|---|---|---|---|")
        for name, folder in (("local", "local"), ("--jobs 2", "jobs2"), ("ray", "ray")):
            other = metrics_of(f"{root}/{folder}")
            same = ("yes (0)" if other == ref
                    else f"same keys: {set(other) == set(ref)}; max rel. diff {max_rel_diff(ref, other):.1e}")
            print(f"| {name} | {walls[name]:.1f} | {walls[name] / n:.2f} | {walls['local'] / walls[name]:.2f}x | "
                  f"{same} |")
        print(f"\nray.init (local instance, 2 CPUs): {ray_init:.1f} s; "
              f"scheduling overhead: {1e3 * per_task:.2f} ms per empty job ({args.empty} jobs)")


if __name__ == "__main__":
    main()
