"""Forward time and peak memory of the zoo models on CPU, at paper size
(192x640) and demo size (96x320), batch 1.

Each (model, size) runs in its own process so that its peak resident memory
(ru_maxrss minus the memory after imports) is its own. Times are medians of
--repeats forward passes after a warm-up, for the depth network and for the
pose (+ intrinsics) network separately, as in the paper's efficiency table.

    python benchmarks/bench_models.py [--models cc,tt_deit] [--sizes paper,demo] [--threads 2]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = r"""
import json, resource, statistics, sys, time
import torch
name, size, repeats, threads = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
torch.set_num_threads(threads)
import robustbench_sfm as rb
from robustbench_sfm.models.sfm import count_parameters
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
m = rb.create_model(name, size=size)
build = time.perf_counter() - t0
h, w = m.input_size
x, y = torch.rand(1, 3, h, w), torch.rand(1, 3, h, w)
def timed(fn):
    with torch.inference_mode():
        fn()
        ts = []
        for _ in range(repeats):
            t = time.perf_counter(); fn(); ts.append(time.perf_counter() - t)
    return statistics.median(ts)
depth_s = timed(lambda: m.depth(x))
pose_s = timed(lambda: m.pose_outputs(x, y))
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"params": count_parameters(m.config())["total"], "build_s": build, "depth_ms": 1000 * depth_s,
                  "pose_ms": 1000 * pose_s, "peak_mb": (peak - base) / 1024, "input": [h, w]}))
"""


def main() -> None:
    from robustbench_sfm.models.zoo import FAMILIES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=",".join(FAMILIES))
    ap.add_argument("--sizes", default="paper,demo")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    import torch

    print(f"zoo forward pass, batch 1, CPU, {args.threads} thread(s), torch {torch.__version__}")
    print(f"{'model':<12} {'size':<6} {'input':>8} {'params':>9} {'depth ms':>9} {'depth fps':>9} "
          f"{'pose ms':>9} {'pose fps':>9} {'peak MB':>8}")
    for name in args.models.split(","):
        for size in args.sizes.split(","):
            out = subprocess.run([sys.executable, "-c", CHILD, name, size, str(args.repeats), str(args.threads)],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                print(f"{name:<12} {size:<6} failed: {out.stderr.strip().splitlines()[-1]}")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"{name:<12} {size:<6} {r['input'][0]:>3}x{r['input'][1]:<4} {r['params'] / 1e6:>8.1f}M "
                  f"{r['depth_ms']:>9.1f} {1000 / r['depth_ms']:>9.2f} "
                  f"{r['pose_ms']:>9.1f} {1000 / r['pose_ms']:>9.2f} "
                  f"{r['peak_mb']:>8.0f}", flush=True)


if __name__ == "__main__":
    main()
