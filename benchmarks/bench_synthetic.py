"""Synthetic world rendering speed on one core: frames/s at 192x640 (target
>= 20) and 96x320, median over frames of a drive (the first frame, which
compiles the kernel, is excluded).

    python benchmarks/bench_synthetic.py [--frames 60]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from robustbench_sfm.data import render  # noqa: E402
from robustbench_sfm.data import world as W  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    t0 = time.perf_counter()
    world = W.build_world(7, 600.0)
    build = time.perf_counter() - t0
    W.texture_bank(0)
    distances = 10.0 + np.arange(args.frames) * 1.1
    poses = W.camera_poses(world, distances)
    print(f"synthetic world: {len(world.boxes)} boxes over 600 m, built in {1000 * build:.0f} ms")
    for h, w in ((192, 640), (96, 320)):
        K = np.array([[0.58 * w, 0, 0.5 * w], [0, 0.58 * w, 0.5 * h], [0, 0, 1.0]])
        render.render_frame(world, poses[0], distances[0], K, h, w)  # compile / load the cached kernel
        times = []
        for pose, s in zip(poses, distances, strict=True):
            t = time.perf_counter()
            render.render_frame(world, pose, float(s), K, h, w)
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        print(f"  {h}x{w}: {1 / med:6.1f} frames/s  (median {1000 * med:.1f} ms/frame over {len(times)} frames)")


if __name__ == "__main__":
    main()
