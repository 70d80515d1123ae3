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


#: RoboDepth's KITTI-C archive keeps these two corruptions again at 1024x320 (blurs whose extent depends on the
#: resolution: its loader reads `<name>_1024x320/` for 1024x320 models), the others only at 640x192
HIGH_RES = (320, 1024)
HIGH_RES_FOLDERS = {"glass_blur": "glass_blur_1024x320", "zoom_blur": "zoom_blur_1024x320"}


def stored_folder(root: Path, name: str, input_size: tuple[int, int] | None) -> str:
    """The folder a corruption is read from: RoboDepth's `<name>_1024x320`
    for a 1024x320 model where the tree has it, else `<name>`."""
    high = HIGH_RES_FOLDERS.get(name)
    if high and input_size is not None and tuple(input_size) == HIGH_RES and (Path(root) / high).is_dir():
        return high
    return name


def stored_file(root: Path, name: str, level: float, sample_id: str) -> Path | None:
    for layout in LAYOUTS:
        p = Path(root) / name / f"{level:g}" / sample_path(sample_id, layout)
        if p.is_file():
            return p
    return None
