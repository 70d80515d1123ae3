"""What identity from content costs (issue 31): the weights digest of the
largest bundled model at 192x640 against one clean card of it on 697 images,
and the data digest of a 697-image KITTI-format split and of RoboDepth's
91-folder KITTI-C layout, first (every file hashed) and repeated (every
file stat'ed and found in the cache).

    python benchmarks/bench_identity.py [--card-images 8] [--kittic-kb 64] [--keep DIR]

The clean card is timed on --card-images images of the synthetic world at
192x640 (after a warm-up batch) and scaled to 697: per-image cost is flat
in the number of images. KITTI-format files are real-sized (1242x375 PNGs,
~1.9 MB velodyne scans); the KITTI-C tree is 91 x 697 files of --kittic-kb
KB each (RoboDepth's are ~0.6-0.9 MB: the first hash scales with bytes,
which the printed MB/s lets you extrapolate; the repeated plan does not).
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

N_TEST = 697


def largest_bundled_model() -> tuple[str, int]:
    from robustbench_sfm.models.sfm import count_parameters
    from robustbench_sfm.models.zoo import FAMILIES, zoo_config

    sizes = {n: count_parameters(zoo_config(n, "paper"))["total"] for n in FAMILIES}
    name = max(sizes, key=sizes.get)
    return name, sizes[name]


def time_weights(tmp: Path, card_images: int) -> dict:
    import robustbench_sfm as rb
    from robustbench_sfm.digests import weights_sha256
    from robustbench_sfm.harness.runner import benchmark

    name, params = largest_bundled_model()
    torch.manual_seed(0)
    ckpt = rb.create_model(name, size="paper").save(tmp / f"{name}_paper.safetensors")
    model = rb.create_model(name, checkpoint=str(ckpt))
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        weights_sha256(model.modules())
        times.append(time.perf_counter() - t0)
    digest = min(times)
    del model
    kw = dict(data="synthetic:192x640", checkpoint=str(ckpt), progress=False, batch_size=4)
    benchmark(name, "clean", limit=4, results=str(tmp / "warm"), **kw)  # renders the split, warms the kernels
    t0 = time.perf_counter()
    benchmark(name, "clean", limit=card_images, results=str(tmp / "card"), **kw)
    card = (time.perf_counter() - t0) / card_images * N_TEST
    return {"model": name, "params": params, "digest_s": digest, "card_697_s": card}


def make_kitti(root: Path, n: int) -> tuple[Path, Path]:
    """A KITTI raw tree of one drive with real-sized files: n split frames 3 apart (own neighbours)."""
    date, drive = "2011_09_26", "2011_09_26_drive_0002_sync"
    d = root / date
    (d / drive / "image_02" / "data").mkdir(parents=True)
    (d / drive / "velodyne_points" / "data").mkdir(parents=True)
    (d / "calib_cam_to_cam.txt").write_text("S_rect_02: 1242 375\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
                                            "P_rect_02: 721 0 609 0 0 721 172 0 0 0 1 0\n")
    (d / "calib_velo_to_cam.txt").write_text("R: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\n")
    rng = np.random.default_rng(0)
    # a photo-like PNG (smooth + noise compresses to ~0.7 MB, like KITTI's); copies are byte-identical, which
    # does not matter here: every file is read and hashed on its own
    base = np.cumsum(rng.integers(-3, 4, (375, 1242, 3)), axis=1).clip(0, 255).astype(np.uint8)
    png = root / "frame.png"
    Image.fromarray(base).save(png)
    velo = rng.standard_normal(120_000 * 4).astype(np.float32).tobytes()
    frames = [1 + 3 * i for i in range(n)]
    for f in frames:
        for g in (f - 1, f, f + 1):
            shutil.copyfile(png, d / drive / "image_02" / "data" / f"{g:010d}.png")
        (d / drive / "velodyne_points" / "data" / f"{f:010d}.bin").write_bytes(velo)
    split = root / "test_files.txt"
    split.write_text("".join(f"{date}/{drive} {f} l\n" for f in frames))
    return root, split


def time_kitti(tmp: Path, n: int) -> dict:
    from robustbench_sfm.data import open_dataset
    from robustbench_sfm.digests import FileHashCache, files_sha256

    root, split = make_kitti(tmp / "kitti", n)
    os.sync()
    ds = open_dataset(f"kitti:{root}", "test", split_file=str(split))
    files = ds.files()
    mb = sum(f.stat().st_size for f in files) / 1e6
    cache = FileHashCache(tmp / "kitti.sqlite")
    t0 = time.perf_counter()
    files_sha256(root, ds.files(), cache)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    files_sha256(root, open_dataset(f"kitti:{root}", "test", split_file=str(split)).files(), cache)
    again = time.perf_counter() - t0
    return {"files": len(files), "mb": mb, "first_s": first, "again_s": again}


def time_kittic(tmp: Path, n: int, kb: int) -> dict:
    import corruptions
    from robustbench_sfm.digests import FileHashCache, files_sha256

    root = tmp / "kitti_c"
    blob = np.random.default_rng(1).integers(0, 255, kb * 1024, dtype=np.uint8).tobytes()
    folders = []
    for name in corruptions.KITTI_C_NAMES:
        for sev in range(1, 6):
            folder = root / name / str(sev) / "kitti_data" / "2011_09_26" / "drive" / "image_02" / "data"
            folder.mkdir(parents=True)
            for i in range(n):
                (folder / f"{i:010d}.png").write_bytes(blob)
            folders.append(root / name / str(sev))
    folders.append(root / "clean")  # the 91st: RoboDepth's clean copy
    (root / "clean").mkdir()
    for i in range(n):
        (root / "clean" / f"{i:010d}.png").write_bytes(blob)
    os.sync()
    cache = FileHashCache(tmp / "kittic.sqlite")

    def plan_all():
        for f in folders:
            files_sha256(f, sorted(f.rglob("*.png")), cache)

    t0 = time.perf_counter()
    plan_all()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan_all()
    again = time.perf_counter() - t0
    return {"folders": len(folders), "files": len(folders) * n, "mb": len(folders) * n * kb / 1000,
            "first_s": first, "again_s": again}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--card-images", type=int, default=8)
    ap.add_argument("--images", type=int, default=N_TEST)
    ap.add_argument("--kittic-kb", type=int, default=64)
    ap.add_argument("--skip-weights", action="store_true")
    ap.add_argument("--keep", default=None, help="build the fixtures here and keep them")
    args = ap.parse_args()
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="bench-identity-"))
    tmp.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RBSFM_CACHE", str(tmp / "cache"))
    try:
        rows = []
        if not args.skip_weights:
            w = time_weights(tmp, args.card_images)
            rows.append((f"weights digest, {w['model']} 192x640 ({w['params'] / 1e6:.0f} M params)",
                         f"{w['digest_s']:.2f} s", f"one clean card on 697 images: {w['card_697_s']:.0f} s "
                         f"(from {args.card_images}); digest = {100 * w['digest_s'] / w['card_697_s']:.2f} %"))
        k = time_kitti(tmp, args.images)
        rows.append((f"KITTI split, {args.images} samples: {k['files']} files, {k['mb']:.0f} MB",
                     f"first {k['first_s']:.2f} s ({k['mb'] / k['first_s']:.0f} MB/s)",
                     f"repeated {k['again_s']:.3f} s"))
        c = time_kittic(tmp, args.images, args.kittic_kb)
        rows.append((f"KITTI-C layout: {c['folders']} folders, {c['files']} files of {args.kittic_kb} KB "
                     f"({c['mb']:.0f} MB)", f"first {c['first_s']:.1f} s ({c['mb'] / c['first_s']:.0f} MB/s)",
                     f"repeated {c['again_s']:.2f} s"))
        print("| what | digest | against |\n|---|---|---|")
        for r in rows:
            print("| " + " | ".join(r) + " |")
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
