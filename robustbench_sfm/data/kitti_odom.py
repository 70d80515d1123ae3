"""KITTI odometry: sequences/NN/image_2/*.png, sequences/NN/calib.txt,
poses/NN.txt (camera-0 poses relative to frame 0, camera-to-world)."""
from __future__ import annotations

from pathlib import Path

import torch

from ..errors import InputError
from .images import read_pose_rows, read_rgb
from .kitti import _need, read_calib_file
from .sample import Sample, to_tensor_image

TEST_SEQUENCES = ("09", "10")
TRAIN_SEQUENCES = tuple(f"{i:02d}" for i in range(9))


class KittiOdomDataset(torch.utils.data.Dataset):
    """Every frame of the chosen sequences, in order, with ±1 neighbours where
    they exist. split: '09', '10', 'test' (09 + 10), 'train' (00-08), or a
    comma-separated list of sequence numbers."""

    name = "kitti-odom"
    protocol = "kitti_eigen"

    def __init__(self, root: str | Path, split: str = "test", *, camera: int = 2):
        self.root = Path(root)
        if split == "test":
            seqs = TEST_SEQUENCES
        elif split == "train":
            seqs = tuple(s for s in TRAIN_SEQUENCES if (self.root / "sequences" / s).is_dir())
        else:
            seqs = tuple(f"{int(s):02d}" for s in split.split(",")) if all(
                s.strip().isdigit() for s in split.split(",")) else ()
            if not seqs:
                raise InputError(f"kitti-odom split {split!r}: expected test, train or sequence numbers like 09,10")
        self.split, self.camera = split, camera
        self.items, self._seq = [], {}
        for seq in seqs:
            d = self.root / "sequences" / seq
            img_dir = d / f"image_{camera}"
            if not img_dir.is_dir():
                raise InputError(f"kitti-odom sequence {seq}: {img_dir} does not exist")
            frames = sorted(img_dir.glob("*.png")) or sorted(img_dir.glob("*.jpg"))
            if not frames:
                raise InputError(f"kitti-odom sequence {seq}: no images in {img_dir}")
            calib_path = d / "calib.txt"
            K = _need(read_calib_file(calib_path), f"P{camera}", 12, calib_path).reshape(3, 4)[:, :3].copy()
            pose_path = self.root / "poses" / f"{seq}.txt"
            poses = read_pose_rows(pose_path) if pose_path.exists() else None
            if poses is not None and len(poses) != len(frames):
                raise InputError(f"{pose_path}: {len(poses)} poses for {len(frames)} images in {img_dir}")
            self._seq[seq] = {"frames": frames, "K": K, "poses": poses}
            self.items += [(seq, i) for i in range(len(frames))]

    def sequences(self) -> dict[str, list[int]]:
        """Sample indices of each sequence, in frame order (for trajectories)."""
        out: dict[str, list[int]] = {}
        for idx, (seq, _) in enumerate(self.items):
            out.setdefault(seq, []).append(idx)
        return out

    def __len__(self) -> int:
        return len(self.items)

    def sample_id(self, idx: int) -> str:
        seq, i = self.items[idx]
        return f"kitti-odom/{seq}/{i:06d}"

    def files(self) -> list[Path]:
        """Every file the split's samples read (frames, calibration, poses)."""
        out: list[Path] = []
        for seq, s in self._seq.items():
            out += [*s["frames"], self.root / "sequences" / seq / "calib.txt"]
            if s["poses"] is not None:
                out.append(self.root / "poses" / f"{seq}.txt")
        return sorted(out)

    def __getitem__(self, idx: int) -> Sample:
        seq, i = self.items[idx]
        s = self._seq[seq]
        frames, poses = s["frames"], s["poses"]
        context, context_pose = {}, {}
        for off in (-1, 1):
            j = i + off
            if 0 <= j < len(frames):
                context[off] = to_tensor_image(read_rgb(frames[j]))
                if poses is not None:
                    context_pose[off] = torch.from_numpy(poses[j].copy())
        return Sample(
            id=self.sample_id(idx),
            image=to_tensor_image(read_rgb(frames[i])),
            K=torch.tensor(s["K"], dtype=torch.float32),
            context=context,
            pose_gt=None if poses is None else torch.from_numpy(poses[i].copy()),
            context_pose_gt=context_pose,
            sequence=seq, frame=i,
        )
