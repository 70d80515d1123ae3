"""`folder`: your own images, with optional depth, intrinsics and poses.

    <root>/images/*.png|jpg            frames, a sequence in file-name order
    <root>/depth/<stem>.npy            depth in metres (HxW), or
    <root>/depth/<stem>.png            16-bit depth, value / depth_scale metres
    <root>/K.txt                       3x3 (or fx fy cx cy) in pixels of the images
    <root>/poses.txt                   optional, 12 numbers per image (3x4 camera-to-world)
    <root>/config.json                 optional: {"depth_scale": 256, "sequence": true}

Without K.txt the KITTI average (fx = 0.58 W, fy = 1.92 H, centred) is used,
with a warning. With "sequence": false frames get no neighbours. Depth is
optional: without it a run is label-free (measure/reference.py).

Photos rarely have a model's aspect ratio (a 16:9 dash-cam frame, a 640x192
network). ``fit`` says how they reach it: 'crop' (default) cuts the centred
window of the model's aspect out of every image, its neighbours and its depth,
and moves K's principal point by the cut (focal lengths unchanged), so the
network sees undistorted geometry; 'resize' stretches the whole image (K
scaled per axis, as for KITTI). Said once per run, on stderr. A folder has one
split, 'test'.
"""
from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import torch

from ..errors import InputError
from .images import read_depth_npy, read_depth_png, read_pose_rows, read_rgb
from .sample import Sample, to_tensor_image

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
SPLITS = ("test",)
FITS = ("crop", "resize")
_SAID: set = set()  # (root, fit, sizes) said once per process
KITTI_NORMALISED_K = (0.58, 1.92, 0.5, 0.5)


def image_sizes(paths: list[Path]) -> dict[tuple[int, int], Path]:
    """(W, H) -> the first image of that size (PIL reads only the header)."""
    from PIL import Image

    out: dict[tuple[int, int], Path] = {}
    for p in paths:
        try:
            with Image.open(p) as img:
                out.setdefault(img.size, p)
        except Exception as exc:  # noqa: BLE001 - PIL raises many types for bad files
            raise InputError(f"cannot read image {p}: {exc}") from exc
    return out


def read_K(path: Path) -> np.ndarray:
    try:
        values = [float(v) for v in path.read_text().split()]
    except ValueError:
        raise InputError(f"{path}: intrinsics must be numbers") from None
    if len(values) == 9:
        return np.array(values).reshape(3, 3)
    if len(values) == 4:
        fx, fy, cx, cy = values
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    raise InputError(f"{path}: expected 9 numbers (3x3 K) or 4 (fx fy cx cy), got {len(values)}")


class FolderDataset(torch.utils.data.Dataset):
    name = "folder"
    protocol = "kitti_eigen"

    def __init__(self, root: str | Path, split: str = "test", *, aspect_of: tuple[int, int] | None = None,
                 fit: str = "crop"):
        """``aspect_of``: the model's input (H, W) whose aspect ratio ``fit`` = 'crop' cuts images to."""
        from ..errors import unknown_name

        if split not in SPLITS:
            raise unknown_name(f"folder {root} split", split, SPLITS)
        if fit not in FITS:
            raise unknown_name("--fit", fit, FITS)
        self.root, self.split, self.fit = Path(root), split, fit
        self.model_aspect = None if aspect_of is None else aspect_of[1] / aspect_of[0]
        self.aspect = None if fit == "resize" else self.model_aspect  # what the crop cuts to
        img_dir = self.root / "images"
        if not img_dir.is_dir():
            raise InputError(f"folder dataset {self.root}: no images/ folder")
        self.images = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.images:
            raise InputError(f"folder dataset {self.root}: images/ holds no .png or .jpg files")
        cfg_path = self.root / "config.json"
        try:
            self.config = json.loads(cfg_path.read_text()) if cfg_path.exists() else {}
        except json.JSONDecodeError as exc:
            raise InputError(f"{cfg_path}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
        self.depth_scale = float(self.config.get("depth_scale", 256.0))
        self.sequence = bool(self.config.get("sequence", True))
        k_path = self.root / "K.txt"
        self.K = read_K(k_path) if k_path.exists() else None
        if self.K is None:
            warnings.warn(f"{self.root}: no K.txt, using KITTI's average intrinsics", stacklevel=2)
        else:  # one K in pixels fits one image size: mixed sizes would each be scaled from the wrong one
            sizes = image_sizes(self.images)
            if len(sizes) > 1:
                (w1, h1), (w2, h2) = list(sizes)[:2]
                raise InputError(f"{k_path}: one K in pixels, but images/ holds images of {len(sizes)} sizes "
                                 f"({sizes[(w1, h1)].name} is {w1}x{h1}, {sizes[(w2, h2)].name} {w2}x{h2}); give "
                                 "every image one size, or remove K.txt (each image then takes KITTI's average "
                                 "intrinsics at its own size)")
        self._say_fit()
        pose_path = self.root / "poses.txt"
        self.poses = read_pose_rows(pose_path) if pose_path.exists() else None
        if self.poses is not None and len(self.poses) != len(self.images):
            raise InputError(f"{pose_path}: {len(self.poses)} poses for {len(self.images)} images")

    def window(self, h: int, w: int) -> tuple[int, int, int, int]:
        """(top, left, height, width) of the centred window of the model's aspect in an h x w image
        (the whole image with fit 'resize', or where the aspects agree to a pixel)."""
        if self.aspect is None:
            return 0, 0, h, w
        if w / h > self.aspect:  # wider than the model: cut the sides
            cw = max(1, min(w, round(h * self.aspect)))
            return 0, (w - cw) // 2, h, cw
        ch = max(1, min(h, round(w / self.aspect)))
        return (h - ch) // 2, 0, ch, w

    def fit_identity(self) -> str:
        """What the fit does to these images, for the data's identity: 'resize', or 'crop' with the aspect."""
        return "resize" if self.aspect is None else f"crop{self.aspect:.4f}"

    def _say_fit(self) -> None:
        import sys

        if self.model_aspect is None:
            return
        sizes = image_sizes(self.images)
        differ = [(w, h) for (w, h) in sizes if abs(w / h - self.model_aspect) > 0.5 / h]
        key = (str(self.root), self.fit, self.aspect, tuple(sorted(sizes)))
        if not differ or key in _SAID:
            return
        _SAID.add(key)
        w, h = differ[0]
        if self.fit == "crop":
            _, _, ch, cw = self.window(h, w)
            what = (f"centre-cropped to the model's aspect {self.aspect:.2f} ({w}x{h} -> {cw}x{ch}, K's principal "
                    "point moved by the cut); --fit resize stretches them instead")
        else:
            what = "stretched to the model's input (--fit resize; K scaled per axis)"
        sizes_text = f"{w}x{h}" + (f" and {len(differ) - 1} other size(s)" if len(differ) > 1 else "")
        print(f"rbsfm: folder {self.root}: images of another aspect than the model's input ({sizes_text}): "
              f"{what}", file=sys.stderr)

    def _crop(self, arr, top: int, left: int, h: int, w: int):
        return arr[top: top + h, left: left + w]

    def _K(self, h: int, w: int) -> np.ndarray:
        if self.K is not None:
            return self.K.copy()
        fx, fy, cx, cy = KITTI_NORMALISED_K
        return np.array([[fx * w, 0, cx * w], [0, fy * h, cy * h], [0, 0, 1.0]])

    def depth(self, stem: str):
        d = self.root / "depth"
        if (d / f"{stem}.npy").exists():
            return read_depth_npy(d / f"{stem}.npy")
        if (d / f"{stem}.png").exists():
            return read_depth_png(d / f"{stem}.png", self.depth_scale)
        return None

    def __len__(self) -> int:
        return len(self.images)

    def has_depth_gt(self, indices) -> bool:
        """Whether any of these samples has a depth map (a look at the files, nothing read)."""
        d = self.root / "depth"
        return any((d / f"{self.images[i].stem}{ext}").is_file() for i in indices for ext in (".npy", ".png"))

    def sample_id(self, idx: int) -> str:
        """`folder/<image stem>`: the image's name within the dataset, not the folder's (the same images under
        another folder name are the same samples: their draws, their pairing and their cards agree)."""
        return f"folder/{self.images[idx].stem}"

    def files(self) -> list[Path]:
        """Every file the split's samples read (images, depth, config, K, poses)."""
        out = list(self.images)
        out += [p for p in (self.root / n for n in ("config.json", "K.txt", "poses.txt")) if p.is_file()]
        for path in self.images:
            out += [p for p in (self.root / "depth" / f"{path.stem}{ext}" for ext in (".npy", ".png")) if p.is_file()]
        return sorted(out)

    def __getitem__(self, idx: int) -> Sample:
        path = self.images[idx]
        image = read_rgb(path)
        h0, w0 = image.shape[:2]
        top, left, h, w = self.window(h0, w0)
        context, context_pose = {}, {}
        if self.sequence:
            for off in (-1, 1):
                j = idx + off
                if 0 <= j < len(self.images):
                    near = read_rgb(self.images[j])
                    context[off] = to_tensor_image(self._crop(near, *self.window(*near.shape[:2])))
                    if self.poses is not None:
                        context_pose[off] = torch.from_numpy(self.poses[j].copy())
        depth = self.depth(path.stem)
        if depth is not None and depth.shape != image.shape[:2]:
            raise InputError(f"depth for {path.name} is {depth.shape[1]}x{depth.shape[0]}, "
                             f"the image {image.shape[1]}x{image.shape[0]}")
        if self.K is None:  # KITTI's average is one of KITTI's aspect: taken at the window's size
            K = self._K(h, w)
        else:
            K = self.K.copy()
            K[0, 2] -= left  # the cut moves the principal point; the focal lengths stay
            K[1, 2] -= top
        if depth is not None:
            depth = np.ascontiguousarray(self._crop(depth, top, left, h, w))
        return Sample(
            id=self.sample_id(idx),
            image=to_tensor_image(np.ascontiguousarray(self._crop(image, top, left, h, w))),
            K=torch.tensor(K, dtype=torch.float32),
            context=context,
            depth_gt=None if depth is None else torch.from_numpy(depth)[None],
            pose_gt=None if self.poses is None else torch.from_numpy(self.poses[idx].copy()),
            context_pose_gt=context_pose,
            sequence=self.root.name, frame=idx,
        )
