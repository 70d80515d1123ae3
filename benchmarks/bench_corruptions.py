"""Corruption suite speed: this library vs imagecorruptions 1.1.2, side by side.

Runs every corruption at severity 5 on one 640x192 RGB image on ONE core
(thread pools pinned to 1), the reference through the same compat shim the
fidelity tests use, and prints per-corruption median times and the ratio of
the suite totals. Needs `pip install --no-deps imagecorruptions==1.1.2`.

    python benchmarks/bench_corruptions.py [--repeats 5] [--size 640x192]

Then RoboDepth's three extras and the depth-aware corruptions (on a
ground-plane-plus-sky depth map: 3 m at the bottom row to 80 m at the
horizon), per image on one core, severity 5; target <= 20 ms each.
"""
from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import reference_imagecorruptions as reference  # noqa: E402

from corruptions import DEPTH_NAMES, EXTRA_NAMES, NAMES, corrupt, corrupt_depth_aware  # noqa: E402


def median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000 * statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--reference-repeats", type=int, default=3)
    ap.add_argument("--size", default="640x192", help="WxH")
    args = ap.parse_args()
    w, h = map(int, args.size.lower().split("x"))
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    from skimage import data

    image = cv2.resize(data.astronaut(), (w, h), interpolation=cv2.INTER_AREA)
    try:
        reference.load()
    except ImportError:
        sys.exit("imagecorruptions is not installed: pip install --no-deps imagecorruptions==1.1.2")

    for name in NAMES:  # warm-up: numba compilation / disk cache, texture decoding
        corrupt(image, name, 5, 0)
    rows, ours_total, ref_total = [], 0.0, 0.0
    for name in NAMES:
        seeds = iter(range(10**6))
        ours = median_ms(lambda name=name, seeds=seeds: corrupt(image, name, 5, next(seeds)), args.repeats)
        ref_repeats = 1 if name == "glass_blur" else args.reference_repeats
        ref = median_ms(lambda name=name: reference.corrupt(image, name, 5), ref_repeats)
        rows.append((name, ref, ours))
        ours_total += ours
        ref_total += ref
    print(f"corruption suite, severity 5, {w}x{h}, one core (torch {torch.__version__}, numpy {np.__version__})")
    print(f"{'corruption':<20} {'imagecorruptions ms':>20} {'rbsfm ms':>10} {'speed-up':>9}")
    for name, ref, ours in rows:
        print(f"{name:<20} {ref:>20.1f} {ours:>10.1f} {ref / ours:>8.1f}x")
    print(f"{'total (15)':<20} {ref_total:>20.1f} {ours_total:>10.1f} {ref_total / ours_total:>8.1f}x")
    print(f"{'mean (15)':<20} {ref_total / 15:>20.1f} {ours_total / 15:>10.1f}")
    rows_h = np.linspace(0.0, 1.0, h)[:, None]
    depth = np.broadcast_to(np.where(rows_h < 0.4, 80.0, 3.0 + 77.0 * ((1.0 - rows_h) / 0.6) ** 2), (h, w)).copy()
    print(f"\nRoboDepth's extras and the depth-aware corruptions, {w}x{h}, one core (target <= 20 ms)")
    print(f"{'corruption':<24} {'sev 1 ms':>9} {'sev 5 ms':>9}")
    for name in (*EXTRA_NAMES, *DEPTH_NAMES):
        seeds = iter(range(10**6))

        def run(s, name=name, seeds=seeds):
            if name in DEPTH_NAMES:
                return corrupt_depth_aware(image, depth, name, s, next(seeds))
            return corrupt(image, name, s, next(seeds))
        run(5)
        t1, t5 = median_ms(lambda: run(1), args.repeats), median_ms(lambda: run(5), args.repeats)
        flag = "" if max(t1, t5) <= 20 else "  (over target)"
        print(f"{name:<24} {t1:>9.1f} {t5:>9.1f}{flag}")


if __name__ == "__main__":
    main()
