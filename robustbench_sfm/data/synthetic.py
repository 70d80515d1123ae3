"""`synthetic`: the embedded default dataset, rendered from the procedural
world (world.py, render.py) and cached in the user cache folder.

Splits: `train` and `val` (sequences with stationary stretches in train),
`test` (an Eigen-like set of single frames, each with both neighbours, from
separate streets), and `odom` (two sequences of more than 1 km with GT poses,
for the KITTI 100-800 m metric). Every sequence has its own street and its
own intrinsics. Depth GT is exact (camera z; 0 = sky) for val and test.
"""
from __future__ import annotations

import functools
import hashlib
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..cache import cache_dir, publish_dir, temp_dir_next_to
from ..errors import InputError
from . import render
from . import world as W
from .sample import Sample, to_tensor_image

SPLITS = ("train", "val", "test", "odom")
SPLIT_CODE = {"train": 11, "val": 12, "test": 13, "odom": 14}
DEMO_SIZE, PAPER_SIZE = (96, 320), (192, 640)


@dataclass(frozen=True)
class SyntheticConfig:
    seed: int = 0
    train_sequences: int = 8
    train_frames: int = 300
    val_sequences: int = 2
    val_frames: int = 60
    test_sequences: int = 4
    test_samples: int = 50  # per sequence
    test_stride: int = 8  # frames between test samples
    odom_sequences: int = 2
    odom_length: float = 1100.0  # metres per odometry sequence

    def key(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:12]

    def n_sequences(self, split: str) -> int:
        return {"train": self.train_sequences, "val": self.val_sequences, "test": self.test_sequences,
                "odom": self.odom_sequences}[split]


def _drive(cfg: SyntheticConfig, split: str, rng: np.random.Generator) -> np.ndarray:
    """Arclength of the camera at every frame of one sequence."""
    if split == "odom":
        speed = W.speed_profile(rng, int(cfg.odom_length / 0.3), stationary=True)
        dist = np.cumsum(speed)
        n = int(np.searchsorted(dist, cfg.odom_length)) + 1
        if n > len(dist):
            raise RuntimeError("odometry sequence too short")  # pragma: no cover - slow speeds only
        speed = speed[:n]
    else:
        n = {"train": cfg.train_frames, "val": cfg.val_frames,
             "test": cfg.test_stride * cfg.test_samples + 2}[split]
        speed = W.speed_profile(rng, n, stationary=(split == "train"))
    return 10.0 + np.concatenate([[0.0], np.cumsum(speed[1:])])


def kept_frames(cfg: SyntheticConfig, split: str, n_frames: int) -> np.ndarray:
    """Frames that are rendered: all, or for test the samples and their neighbours."""
    if split != "test":
        return np.arange(n_frames)
    centres = 1 + cfg.test_stride * np.arange(cfg.test_samples)
    return np.unique(np.concatenate([centres - 1, centres, centres + 1]))


def _street(cfg: SyntheticConfig, split: str, index: int) -> tuple[np.random.Generator, np.ndarray, W.World]:
    """(the sequence's generator after its street was drawn, the camera's arclength per frame, the street)."""
    rng = np.random.default_rng([cfg.seed, SPLIT_CODE[split], index])
    distances = _drive(cfg, split, rng)
    return rng, distances, W.build_world(int(rng.integers(2**31)), float(distances[-1]))


@functools.lru_cache(maxsize=8)
def sequence_street(cfg: SyntheticConfig, split: str, index: int) -> tuple[W.World, np.ndarray]:
    """(the street of sequence ``index`` of ``split``, the camera's arclength at each of its frames), rebuilt from
    the generator that rendered it: what objects placed into its views are rendered into (data/targets.py)."""
    _, distances, world = _street(cfg, split, index)
    return world, distances


def generate_sequence(cfg: SyntheticConfig, split: str, index: int, size: tuple[int, int], out: Path) -> None:
    rng, distances, world = _street(cfg, split, index)
    poses = W.camera_poses(world, distances)
    h, w = size
    fxn, fyn, cxn, cyn = W.random_intrinsics(rng)
    K = np.array([[fxn * w, 0, cxn * w], [0, fyn * h, cyn * h], [0, 0, 1.0]])
    frames = kept_frames(cfg, split, len(distances))
    images = np.empty((len(frames), h, w, 3), dtype=np.uint8)
    depth = np.empty((len(frames), h, w), dtype=np.float32)
    for i, f in enumerate(frames):
        images[i], depth[i] = render.render_frame(world, poses[f], float(distances[f]), K, h, w, cfg.seed)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "images.npy", images)
    if split in ("val", "test"):
        np.save(out / "depth.npy", depth)
    np.save(out / "poses.npy", poses[frames])
    np.save(out / "frames.npy", frames)
    meta = {"split": split, "index": index, "K": K.tolist(), "intrinsics_normalised": [fxn, fyn, cxn, cyn],
            "n_frames": int(len(distances)), "length_m": float(distances[-1] - distances[0]),
            "generator_version": W.GENERATOR_VERSION}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))


def split_dir(cfg: SyntheticConfig, split: str, size: tuple[int, int], root: Path | None = None,
              progress: bool = True) -> Path:
    """The cached folder of a split, generating it first if needed."""
    if split not in SPLITS:
        from ..errors import unknown_name

        raise unknown_name("synthetic split", split, SPLITS)
    h, w = size
    if h % 32 or w % 32:
        raise InputError(f"synthetic size {h}x{w}: height and width must be multiples of 32")
    base = root or cache_dir("synthetic")
    final = base / f"v{W.GENERATOR_VERSION}-{cfg.key()}" / f"{h}x{w}" / split
    if (final / "done").exists():
        return final
    tmp = temp_dir_next_to(final)
    n = cfg.n_sequences(split)
    for i in range(n):
        if progress:
            print(f"rbsfm: rendering synthetic {split} split, sequence {i + 1}/{n} at {h}x{w} "
                  f"(cached for next time)", file=sys.stderr, flush=True)
        generate_sequence(cfg, split, i, size, tmp / f"{i:02d}")
    (tmp / "done").write_text("ok\n")
    return publish_dir(tmp, final)


@dataclass(frozen=True)
class Street:
    """What rendered a sequence: its street, the camera's arclength per frame, the texture seed, K (pixels, float64)
    at the split's size (height, width)."""

    world: W.World
    arclength: np.ndarray
    texture_seed: int
    K: np.ndarray
    size: tuple[int, int]

    def K_at(self, size: tuple[int, int]) -> np.ndarray:
        """K at another render size."""
        K = np.array(self.K, dtype=np.float64)
        K[0] *= size[1] / self.size[1]
        K[1] *= size[0] / self.size[0]
        return K


class SyntheticDataset(torch.utils.data.Dataset):
    """Samples of one split; indexable, picklable (for DataLoader workers)."""

    name = "synthetic"

    def __init__(self, split: str = "test", size: tuple[int, int] = DEMO_SIZE, config: SyntheticConfig | None = None,
                 root: Path | None = None, progress: bool = True):
        self.split, self.size = split, tuple(size)
        self.config = config or SyntheticConfig()
        self.root = split_dir(self.config, split, self.size, root, progress)
        self._seqs = []
        self.index: list[tuple[int, int]] = []  # (sequence, position in the stored frames)
        for i in range(self.config.n_sequences(split)):
            d = self.root / f"{i:02d}"
            frames = np.load(d / "frames.npy")
            meta = json.loads((d / "meta.json").read_text())
            self._seqs.append({"dir": d, "frames": frames, "K": np.array(meta["K"]), "meta": meta,
                               "pos": {int(f): p for p, f in enumerate(frames)}})
            if split == "test":
                centres = 1 + self.config.test_stride * np.arange(self.config.test_samples)
                self.index += [(i, self._seqs[-1]["pos"][int(c)]) for c in centres]
            elif split == "odom":
                self.index += [(i, p) for p in range(len(frames))]
            else:  # train / val: frames with both neighbours
                self.index += [(i, p) for p in range(1, len(frames) - 1)]
        self._arrays: dict = {}

    def version(self) -> str:
        return f"v{W.GENERATOR_VERSION}-{self.config.key()}"

    def street_of(self, sample: Sample) -> Street:
        """The street a sample of this split was rendered in, with how it was rendered."""
        seq = int(sample.sequence.rpartition("-")[2])
        world, arclength = sequence_street(self.config, self.split, seq)
        return Street(world, arclength, self.config.seed, self._seqs[seq]["K"], self.size)

    def _array(self, seq: int, name: str):
        key = (seq, name)
        if key not in self._arrays:
            path = self._seqs[seq]["dir"] / f"{name}.npy"
            self._arrays[key] = np.load(path, mmap_mode="r") if path.exists() else None
        return self._arrays[key]

    def __len__(self) -> int:
        return len(self.index)

    def sequence(self, i: int) -> dict:
        """Metadata, frames and camera-to-world poses of stored sequence i."""
        s = self._seqs[i]
        return {"meta": s["meta"], "frames": s["frames"], "poses": np.load(s["dir"] / "poses.npy"), "K": s["K"]}

    def __getitem__(self, idx: int) -> Sample:
        seq, p = self.index[idx]
        s = self._seqs[seq]
        frame = int(s["frames"][p])
        images, poses, depth = self._array(seq, "images"), self._array(seq, "poses"), self._array(seq, "depth")
        context, context_pose = {}, {}
        for off in (-1, 1):
            q = s["pos"].get(frame + off)
            if q is not None:
                context[off] = to_tensor_image(images[q])
                context_pose[off] = torch.from_numpy(np.array(poses[q]))
        return Sample(
            id=f"synthetic/{self.split}-{seq:02d}/{frame:06d}",
            image=to_tensor_image(images[p]),
            K=torch.tensor(s["K"], dtype=torch.float32),
            context=context,
            depth_gt=None if depth is None else torch.from_numpy(np.array(depth[p]))[None],
            pose_gt=torch.from_numpy(np.array(poses[p])),
            context_pose_gt=context_pose,
            sequence=f"{self.split}-{seq:02d}",
            frame=frame,
        )
