"""Harness overhead and overlap: the wall time of whole runs against the work
they cannot avoid, measured side by side in one process.

For each configuration (model, suite, --limit) it runs the suite twice into
fresh results folders, with the same torch threads:

- sequentially (`--workers 0`: load, corrupt, predict, score one after the
  other); its cards' `timings.stages` give the stage times: loading (read +
  LANCZOS resize, once per run: a pass shares it), corrupting (every
  corruption card's draws), predicting (forward passes; K and pose where the
  model has them), scoring (resize to GT + metrics), attacking (PGD and the
  attack cards' checks);
- pipelined (the default `--workers 1`: the next chunk is loaded and
  corrupted by a worker thread while the model predicts the current one).

It prints the sum of the stages and the slowest stage, and each wall time
against both: over-sum = wall / sum - 1 (target <= +10 % for both paths),
and for the pipelined run wall / slowest stage (target <= 1.2 with
--threads 1 and one worker on a 2-core machine, `--suite corruptions`: the
two stages on different cores overlap). What is in neither stage (planning,
writing cards and previews, the energy meter) is the fixed cost, shown per
card. Peak memory of a whole pipelined `--suite corruptions` run at two
--limit sizes (each in its own process) must not grow with the number of
images: the anonymous part (what the harness holds) is the flat one; total
RSS also counts the memory-mapped dataset pages it has read.

    python benchmarks/bench_harness.py [--threads 1] [--quick]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import torch

import robustbench_sfm as rb
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.results import load_cards_list
from robustbench_sfm.training.demo_zoo import demo_checkpoint

STAGES = ("load", "corrupt", "predict", "score", "attack")


def paper_monodepth2():
    """Monodepth2 ResNet-18 at its paper size (192x640), random weights: what
    a released checkpoint costs per frame."""
    torch.manual_seed(0)
    return rb.create_model("monodepth2", size="paper").eval()


def make_model(spec: str):
    return paper_monodepth2() if spec == "monodepth2@paper" else spec


def run(model_spec: str, suite: str, limit: int, workers: int, threads: int) -> tuple[float, list[dict]]:
    model = make_model(model_spec)
    with tempfile.TemporaryDirectory() as res:
        t = time.perf_counter()
        rb.benchmark(model, suite, limit=limit, results=res, progress=False, workers=workers, threads=threads,
                     random_weights=model_spec == "monodepth2@paper")
        wall = time.perf_counter() - t
        return wall, load_cards_list(res)


def stage_sums(cards: list[dict]) -> dict:
    out = dict.fromkeys(STAGES, 0.0)
    for c in cards:
        for k, v in (c["timings"].get("stages") or {}).items():
            out[k if k in out else "load"] += v  # "inputs" (clean / attack cards): preparing them
    return out


def status_mb(*fields: str) -> dict:
    """Fields of /proc/self/status in MB. Not getrusage: Linux carries
    ru_maxrss over from the parent through fork and exec."""
    out = {}
    with open("/proc/self/status") as f:
        for line in f:
            name = line.split(":")[0]
            if name in fields:
                out[name] = int(line.split()[1]) / 1024
    return out


def child(model: str, limit: int, threads: int) -> None:
    """Peak RSS of one run (VmHWM), and the peak of its anonymous part (sampled
    at 50 Hz): the dataset is memory-mapped, so its pages count in RSS as they
    are read (file-backed, reclaimable), while what the harness itself holds
    is anonymous memory."""
    import threading

    peak, done = [0.0], threading.Event()

    def sample():
        while not done.wait(0.02):
            peak[0] = max(peak[0], status_mb("RssAnon")["RssAnon"])

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    run(model, "corruptions", limit, 1, threads)
    done.set()
    sampler.join()
    peak[0] = max(peak[0], status_mb("RssAnon")["RssAnon"])
    print(json.dumps({"peak_rss_mb": status_mb("VmHWM")["VmHWM"], "peak_anon_mb": peak[0]}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the target is stated for 1)")
    ap.add_argument("--quick", action="store_true", help="only the demo model's corruptions at --limit 16")
    ap.add_argument("--rss-limits", default="16,200")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        model, limit = args.child.rsplit(",", 1)
        return child(model, int(limit), args.threads)
    torch.set_num_threads(args.threads)
    demo = "monodepth2"
    demo_checkpoint(demo)
    open_dataset("synthetic", "test")  # rendered before anything is timed
    configs = [(demo, "corruptions", 16)]
    if not args.quick:
        open_dataset("synthetic", "test", size=(192, 640))
        configs += [(demo, "corruptions", 200), (demo, "pgd", 16), ("monodepth2@paper", "corruptions", 8),
                    ("monodepth2@paper", "pgd", 2)]
    print(f"{os.cpu_count()} cores, torch threads {args.threads}, one preparing worker thread; "
          f"demo model {demo} (96x320), paper-size model monodepth2 ResNet-18 (192x640)\n")
    print("| model | suite | --limit | load s | corrupt s | predict s | score s | attack s | sum s | slowest |"
          " sequential s (over sum) | pipelined s (over sum) | pipelined / slowest | fixed ms/card |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for model, suite, limit in configs:
        run(model, "corruptions", 4, 1, args.threads)  # warm-up: JIT caches, textures, first allocations
        seq_wall, seq_cards = run(model, suite, limit, 0, args.threads)
        pipe_wall, _ = run(model, suite, limit, 1, args.threads)
        st = stage_sums(seq_cards)
        total = sum(st.values())
        slow_name, slow = max(st.items(), key=lambda kv: kv[1])
        fixed = 1000 * (seq_wall - total) / len(seq_cards)
        label = "monodepth2 (paper size)" if model.endswith("@paper") else f"{model} (demo)"
        print(f"| {label} | {suite} | {limit} | " + " | ".join(f"{st[k]:.1f}" for k in STAGES)
              + f" | {total:.1f} | {slow_name} {slow:.1f} | {seq_wall:.1f} ({100 * (seq_wall / total - 1):+.1f} %) | "
              f"{pipe_wall:.1f} ({100 * (pipe_wall / total - 1):+.1f} %) | {pipe_wall / slow:.2f} | {fixed:.0f} |",
              flush=True)
    print("\n| --limit | peak RSS MB | of it anonymous (not the memory-mapped data) MB |\n|---|---|---|")
    for lim in (int(v) for v in args.rss_limits.split(",")):
        out = subprocess.run([sys.executable, __file__, "--child", f"{demo},{lim}", "--threads", str(args.threads)],
                             capture_output=True, text=True, check=True).stdout
        mem = json.loads(out.strip().splitlines()[-1])
        print(f"| {lim} | {mem['peak_rss_mb']:.0f} | {mem['peak_anon_mb']:.0f} |", flush=True)


if __name__ == "__main__":
    main()
