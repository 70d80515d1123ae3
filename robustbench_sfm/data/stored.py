"""Corrupted images stored on disk: rbsfm's export layout and RoboDepth's
KITTI-C layout (docs/PROTOCOLS.md §7.5), shared by `rbsfm export-corrupted`
(writes them) and `rbsfm run --corrupted-from` (scores them).

    <root>/<corruption>/<severity>/<sample path>.png
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError

LAYOUTS = ("rbsfm", "kitti-c")


def sample_path(sample_id: str, layout: str = "rbsfm") -> str:
    """Where a sample's image lies under <corruption>/<severity>/: rbsfm's
    <id without its dataset prefix>.png, or for layout 'kitti-c' and a KITTI
    raw sample RoboDepth's kitti_data/<date>/<drive>/image_0{2,3}/data/<frame>.png
    (docs/PROTOCOLS.md §7.5; other datasets keep rbsfm's path)."""
    rel = sample_id.split("/", 1)[-1]
    if ".." in rel.split("/"):
        raise InputError(f"sample id {sample_id!r} cannot be a path")
    if layout == "kitti-c" and sample_id.startswith("kitti/"):
        folder, frame = rel.rsplit("/", 1)
        camera = "image_03" if frame.endswith("_r") else "image_02"
        return f"kitti_data/{folder}/{camera}/data/{frame.removesuffix('_r')}.png"
    return rel + ".png"


def stored_file(root: Path, name: str, level: float, sample_id: str) -> Path | None:
    for layout in LAYOUTS:
        p = Path(root) / name / f"{level:g}" / sample_path(sample_id, layout)
        if p.is_file():
            return p
    return None
