"""Corrupt many images in parallel processes, with results that do not depend
on the number of processes: image i always uses its own generator, derived from
(seed, i) or given explicitly, whichever process runs it."""
from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from .checks import check_severity
from .core import check_name, corrupt


def image_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of image ``index`` in a batch seeded with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def _init_worker() -> None:
    # one thread per process: parallelism comes from the processes
    import cv2

    cv2.setNumThreads(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def _work(args):
    image, name, severity, seed_or_rng, depth = args
    if depth is not None:
        from .depth_aware import corrupt_depth_aware

        return corrupt_depth_aware(image, depth, name, severity, seed_or_rng)
    return corrupt(image, name, severity, seed_or_rng)


def corrupt_batch(
    images: Sequence[np.ndarray] | np.ndarray,
    name: str,
    severity: int = 5,
    *,
    seed: int = 0,
    rngs: Sequence | None = None,
    processes: int = 0,
    depths: Sequence[np.ndarray] | None = None,
) -> list[np.ndarray] | np.ndarray:
    """Corrupt every image with ``name`` at ``severity``.

    rngs: one Generator / int seed per image; default: ``image_rng(seed, i)``.
    processes: 0 runs in this process; N > 0 uses N processes (spawned, so it is
    safe after torch or OpenMP have started threads).
    depths: one dense HxW depth map in metres per image, for the depth-aware
    corruptions (corruptions.depth_aware.DEPTH_NAMES); required for them only.
    Returns a list, or an NxHxWx3 array when given one.
    """
    from .depth_aware import DEPTH_NAMES

    if name in DEPTH_NAMES:
        if depths is None:
            raise ValueError(f"depths: {name!r} needs one depth map (HxW metres) per image")
    else:
        check_name(name)
        depths = None
    check_severity(severity)
    stacked = isinstance(images, np.ndarray)
    items = list(images)
    if rngs is None:
        rngs = [image_rng(seed, i) for i in range(len(items))]
    elif len(rngs) != len(items):
        raise ValueError(f"rngs: got {len(rngs)} generators for {len(items)} images")
    if depths is not None and len(depths) != len(items):
        raise ValueError(f"depths: got {len(depths)} depth maps for {len(items)} images")
    dmaps = list(depths) if depths is not None else [None] * len(items)
    jobs = [(img, name, severity, r, d) for img, r, d in zip(items, rngs, dmaps, strict=True)]
    if processes and processes > 0 and len(items) > 1:
        n = min(int(processes), len(items), os.cpu_count() or 1)
        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker) as pool:
            out = list(pool.map(_work, jobs, chunksize=max(1, len(jobs) // (4 * n))))
    else:
        out = [_work(j) for j in jobs]
    return np.stack(out) if stacked else out
