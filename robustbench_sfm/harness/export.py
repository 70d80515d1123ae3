"""`rbsfm export-corrupted`: the corrupted images this benchmark scores, as a
KITTI-C-style tree other tools can evaluate on (docs/PROTOCOLS.md §7.5).

    <out>/<corruption>/<severity>/<sample path>.png   + <out>/manifest.json

<sample path> is the sample's id without its dataset prefix (for KITTI raw
`<drive>/<frame>`, for synthetic `<split>-<seq>/<frame>`). Images are resized
to --size with LANCZOS *before* corrupting, exactly as `rbsfm run` does for
a model of that input size, and drawn with the same per-sample generators
(seed, sample id, corruption, severity): a card of a model with that input
size scored exactly these bytes. The manifest records the seed, the
corruption parameter hash and the versions; an export folder holding another
manifest is refused before anything is computed. Files that exist are kept,
so an interrupted export resumes; each file is written atomically.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

import corruptions

from ..cards import library_versions
from ..data.stored import LAYOUTS, sample_path
from ..errors import InputError
from ..files import atomic_path, write_atomic
from ..suites import Perturbation, parse_levels

FORMAT, VERSION = "rbsfm-corrupted-export", 1


def parse_size(spec: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in str(spec).lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected HxW such as 192x640, got {spec!r}") from None
    if h < 32 or w < 32:
        raise InputError(f"--size {spec}: the corruptions need at least 32x32")
    return h, w


def export_corrupted(data: str, out: str, *, split: str | None = None, limit: int | None = None,
                     severities: str = "1-5", size: tuple[int, int] = (192, 640), seed: int = 0, processes: int = 0,
                     names: list[str] | None = None, progress: bool = True, layout: str = "rbsfm",
                     split_file: str | None = None) -> dict:
    from ..data.spec import default_split, open_split
    from ..measure.inputs import corrupt_images, load_batch

    split = split or default_split(data)
    levels = [int(v) for v in parse_levels(severities, "severities")]
    if layout not in LAYOUTS:
        raise InputError(f"layout: expected one of {', '.join(LAYOUTS)}, got {layout!r}")
    names = list(names or (corruptions.KITTI_C_NAMES if layout == "kitti-c" else corruptions.NAMES))
    unknown = [n for n in names if n not in corruptions.KITTI_C_NAMES]
    if unknown:
        from ..errors import unknown_name

        raise unknown_name("corruption", unknown[0], corruptions.KITTI_C_NAMES)
    root = Path(out)
    manifest = {"format": FORMAT, "version": VERSION, "data": data, "split": split, "size": list(size),
                "seed": int(seed), "corruptions_params_hash": corruptions.params_hash(),
                "resize": "PIL LANCZOS to size, before corrupting", "layout": layout,
                "paths": "<corruption>/<severity>/<sample path>.png"}
    if split_file:  # KITTI raw: the Monodepth2-format list of the samples (RoboDepth's is Eigen's test list)
        import hashlib

        if not Path(split_file).is_file():
            raise InputError(f"--split-file {split_file}: no such file")
        manifest["split_file_sha256"] = hashlib.sha256(Path(split_file).read_bytes()).hexdigest()
    mpath = root / "manifest.json"
    if mpath.exists():
        old = json.loads(mpath.read_text())
        clash = [k for k in ("format", "data", "split", "size", "seed", "corruptions_params_hash", "layout",
                             "split_file_sha256")
                 if old.get(k, "rbsfm" if k == "layout" else None) != manifest.get(k)]
        if clash:
            raise InputError(f"{root} holds another export ({', '.join(f'{k}: {old.get(k)!r}' for k in clash)}); "
                             "use an empty folder")
    dataset, n = open_split(data, split, size=size, split_file=split_file, limit=limit)
    root.mkdir(parents=True, exist_ok=True)
    manifest.update(severities=levels, corruptions=names, n_images=n, versions=library_versions())
    write_atomic(mpath, json.dumps(manifest, indent=1, sort_keys=True))
    written = skipped = 0
    bar = tqdm(total=n * len(levels) * len(names), unit="img", desc="export", disable=not progress)
    for start in range(0, n, 8):
        chunk = list(range(start, min(start + 8, n)))
        ids = [dataset[i].id for i in chunk]
        batches = None  # loaded lazily: a finished chunk costs only the existence checks
        for name in names:
            for level in levels:
                targets = [root / name / str(level) / sample_path(i, layout) for i in ids]
                if all(t.exists() for t in targets):
                    skipped += len(targets)
                    bar.update(len(targets))
                    continue
                if batches is None:
                    batches = load_batch(dataset, chunk, tuple(size))
                p = Perturbation("corruption", name, float(level))
                for b in batches:
                    imgs = corrupt_images(b, p, seed, processes)
                    for s, img in zip(b.samples, imgs, strict=True):
                        arr = (img.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
                        with atomic_path(root / name / str(level) / sample_path(s.id, layout)) as tmp:
                            Image.fromarray(arr).save(tmp, format="PNG")
                        written += 1
                        bar.update(1)
    bar.close()
    return {"written": written, "skipped": skipped, "manifest": str(mpath), "n_images": n}
