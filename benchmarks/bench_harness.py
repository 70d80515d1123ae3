"""Harness overhead: wall time of `--suite corruptions` and `--suite pgd` on a
demo model against the work the measurement cannot avoid, timed in the same
run: data loading (read + LANCZOS resize), the corruptions, and the model
compute (forward; for attacks every PGD iteration's forward + backward).
Overhead = run - (loading + corruptions + model compute); target <= 10 %.
The attack cards' checks (sanity checks on the first batch, effect checks
on every batch: clean / attacked / uniform-noise predictions and losses) are
extra measured work by design; their share is shown apart.

Peak RSS of a whole `--suite corruptions` run at two --limit sizes (each in
its own process) must not grow with the number of images.

    python benchmarks/bench_harness.py [--model monodepth2] [--limit 16] [--rss-limits 8,64]
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time

import torch

import attacks
import robustbench_sfm as rb
from robustbench_sfm.attack_losses import attack_loss
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.evaluation import predict_depth, protocol_of
from robustbench_sfm.losses import LossConfig
from robustbench_sfm.measure import corrupt_images, load_batch
from robustbench_sfm.suites import get_suite
from robustbench_sfm.training.demo_zoo import demo_checkpoint


def run_suite(name, suite, limit, batch):
    with tempfile.TemporaryDirectory() as res:
        t = time.perf_counter()
        rb.benchmark(name, suite, limit=limit, results=res, progress=False, batch_size=batch)
        return time.perf_counter() - t


def parts(name, suite_name, limit, batch):
    """(loading, corruptions, model compute, check-only compute) seconds for the suite's cards."""
    model = rb.create_model(name, checkpoint=str(demo_checkpoint(name)))
    ds = open_dataset("synthetic", "test", size=model.input_size)
    proto = protocol_of(ds)
    loss_cfg = LossConfig(upsample="nearest" if model.config()["depth"]["type"] == "mt" else "bilinear")
    load = corr = compute = 0.0
    for p in get_suite(suite_name).perturbations:
        for start in range(0, limit, batch):
            t = time.perf_counter()
            batches = load_batch(ds, list(range(start, min(start + batch, limit))), model.input_size)
            load += time.perf_counter() - t
            for b in batches:
                x = b.images
                if p.kind == "corruption":
                    t = time.perf_counter()
                    x = corrupt_images(b, p, 0, 0)
                    corr += time.perf_counter() - t
                t = time.perf_counter()
                if p.kind == "attack":
                    loss_fn, targeted = attack_loss(model, b, p.name, p.params, "cpu", loss_cfg, proto)
                    x, _ = attacks.pgd(x, loss_fn, p.level, targeted=targeted, models=model.modules())
                predict_depth(model, x)
                compute += time.perf_counter() - t
    return load, corr, compute


def child(name, limit):
    run_suite(name, "corruptions", limit, 4)
    print(json.dumps({"maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default="monodepth2")
    ap.add_argument("--limit", type=int, default=16)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--rss-limits", default="8,64")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        return child(args.model, args.child)
    torch.manual_seed(0)
    demo_checkpoint(args.model)
    open_dataset("synthetic", "test")  # rendered before timing
    print(f"{args.model}, {args.limit} images, batch {args.batch_size}, {torch.get_num_threads()} threads")
    print("| suite | run s | loading s | corruptions s | model compute s | overhead |\n|---|---|---|---|---|---|")
    for suite in ("corruptions", "pgd"):
        wall = run_suite(args.model, suite, args.limit, args.batch_size)
        load, corr, compute = parts(args.model, suite, args.limit, args.batch_size)
        over = wall - (load + corr + compute)
        print(f"| {suite} | {wall:.1f} | {load:.1f} | {corr:.1f} | {compute:.1f} | {100 * over / wall:+.1f} % |",
              flush=True)
    print("\n| --limit | peak RSS MB |\n|---|---|")
    for lim in (int(v) for v in args.rss_limits.split(",")):
        out = subprocess.run([sys.executable, __file__, "--model", args.model, "--child", str(lim)],
                             capture_output=True, text=True, check=True).stdout
        print(f"| {lim} | {json.loads(out.strip().splitlines()[-1])['maxrss_mb']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
