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


def stored_params(root: str, names_levels: list[tuple[str, float]], ids: list[str],
                  input_size: tuple[int, int] | None = None, rehash: bool = False) -> dict[tuple, tuple[dict, dict]]:
    """Per (corruption, severity), (params, locators) of the perturbation of cards whose
    corrupted targets are read from ``root`` (an export or RoboDepth's KITTI-C
    tree), checked before any compute: every <corruption>/<severity>/ folder
    and the image of every sample (``ids``) must exist. A card names the
    images it scores by their content: `tree:<digest>` of that folder's files
    for these samples (relative paths, sizes, bytes; digests.files_sha256,
    cached), never by the tree's folder name, which RoboDepth's archive
    always unpacks to. A 1024x320 model (``input_size``) reads RoboDepth's
    `glass_blur_1024x320/` / `zoom_blur_1024x320/` where the tree has them
    (`stored_folder`, recorded on the card). The tree's folder on this machine
    is a locator (``stored_root``): what a job reads, never on a card."""
    from ..digests import default_cache, files_sha256

    base = Path(root)
    if not base.is_dir():
        raise InputError(f"--corrupted-from {root}: no such folder")
    out = {}
    for name, level in names_levels:
        sub = stored_folder(base, name, input_size)
        folder = base / sub / f"{level:g}"
        if not folder.is_dir():
            raise InputError(f"--corrupted-from {root}: no folder {sub}/{level:g}/ for {name}@{level:g}")
        files = []
        for sid in ids:
            f = stored_file(base, sub, level, sid)
            if f is None:
                raise InputError(f"--corrupted-from {root}: {sub}/{level:g}/ has no image of sample {sid} "
                                 f"(looked for {sample_path(sid, 'kitti-c')} and {sample_path(sid)})")
            files.append(f)
        out[(name, float(level))] = ({"stored": f"tree:{files_sha256(folder, files, default_cache(rehash))[:16]}",
                                      **({"stored_folder": sub} if sub != name else {})},
                                     {"stored_root": str(base.resolve())})
    return out
