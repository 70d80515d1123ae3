"""One `Sample` type for every dataset, and batching for torch DataLoaders.

Conventions (docs/ARCHITECTURE.md): images float32 3xHxW RGB in [0, 1]; depth in metres
1xHxW, 0 = no measurement; K 3x3 in pixels at the image's resolution; poses
4x4 camera-to-world; ids are stable strings `dataset/sequence/frame` that
seed every random draw made for the sample.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch


@dataclass
class Sample:
    id: str
    image: torch.Tensor  # 3xHxW float32 in [0, 1]
    K: torch.Tensor  # 3x3 float32, pixels at the image resolution
    context: dict[int, torch.Tensor] = field(default_factory=dict)  # frame offset -> 3xHxW
    depth_gt: torch.Tensor | None = None  # 1xHxW metres (its own resolution), 0 = none
    pose_gt: torch.Tensor | None = None  # 4x4 float64 camera-to-world
    context_pose_gt: dict[int, torch.Tensor] = field(default_factory=dict)
    sequence: str = ""
    frame: int = 0

    def image_uint8(self, image: torch.Tensor | None = None) -> np.ndarray:
        """HxWx3 uint8 view for the corruptions (exact for images read as uint8)."""
        img = self.image if image is None else image
        return np.ascontiguousarray((img.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8))

    @property
    def size(self) -> tuple[int, int]:
        return int(self.image.shape[1]), int(self.image.shape[2])


def to_tensor_image(img_uint8: np.ndarray) -> torch.Tensor:
    """HxWx3 uint8 -> 3xHxW float32 in [0, 1]."""
    return torch.from_numpy(np.array(img_uint8, dtype=np.uint8, copy=True)).permute(2, 0, 1).float().div_(255.0)


def resize_image(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """3xHxW float image resized with PIL's LANCZOS filter on its 8-bit values
    (Monodepth2's and RoboDepth's ANTIALIAS resize before evaluation)."""
    from PIL import Image

    h, w = int(size[0]), int(size[1])
    if tuple(image.shape[1:]) == (h, w):
        return image
    arr = (image.permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
    out = Image.fromarray(arr).resize((w, h), Image.Resampling.LANCZOS)
    return to_tensor_image(np.asarray(out))


def resize_sample(sample: Sample, size: tuple[int, int]) -> Sample:
    """The sample at network resolution: images and neighbours resized, K
    scaled (row 0 by W'/W, row 1 by H'/H); GT depth stays at its own resolution."""
    h0, w0 = sample.size
    h, w = int(size[0]), int(size[1])
    if (h0, w0) == (h, w) and all(tuple(c.shape[1:]) == (h, w) for c in sample.context.values()):
        return sample  # (a neighbour of another size, in a folder of mixed sizes, is resized all the same)
    K = sample.K.clone()
    K[0] *= w / w0
    K[1] *= h / h0
    return Sample(
        id=sample.id, image=resize_image(sample.image, size), K=K,
        context={o: resize_image(c, size) for o, c in sample.context.items()},
        depth_gt=sample.depth_gt, pose_gt=sample.pose_gt, context_pose_gt=dict(sample.context_pose_gt),
        sequence=sample.sequence, frame=sample.frame,
    )


def relative_pose(pose_src_to_world: torch.Tensor, pose_tgt_to_world: torch.Tensor) -> torch.Tensor:
    """T_src<-tgt from two camera-to-world poses: inv(P_src) P_tgt."""
    return torch.linalg.inv(pose_src_to_world) @ pose_tgt_to_world


def collate_samples(samples: Sequence[Sample]) -> dict:
    """Batch samples of one size: stacked images, K, the context offsets every
    sample has, GT depth and poses where all have them, and the ids."""
    batch = {
        "id": [s.id for s in samples],
        "image": torch.stack([s.image for s in samples]),
        "K": torch.stack([s.K for s in samples]),
    }
    common = set.intersection(*(set(s.context) for s in samples)) if samples else set()
    batch["context"] = {o: torch.stack([s.context[o] for s in samples]) for o in sorted(common)}
    if all(s.depth_gt is not None for s in samples) and len({tuple(s.depth_gt.shape) for s in samples}) == 1:
        batch["depth_gt"] = torch.stack([s.depth_gt for s in samples])
    if all(s.pose_gt is not None for s in samples):
        batch["pose_gt"] = torch.stack([s.pose_gt for s in samples])
        both = [o for o in sorted(common) if all(o in s.context_pose_gt for s in samples)]
        batch["context_pose_gt"] = {o: torch.stack([s.context_pose_gt[o] for s in samples]) for o in both}
    return batch


def make_loader(dataset, batch_size: int = 4, *, shuffle: bool = False, workers: int = 0, seed: int = 0,
                drop_last: bool = False):
    """A torch DataLoader over any of the datasets, batching with collate_samples;
    the shuffle order is fixed by ``seed``."""
    from torch.utils.data import DataLoader

    g = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=workers,
                      collate_fn=collate_samples, generator=g, drop_last=drop_last,
                      persistent_workers=workers > 0)
