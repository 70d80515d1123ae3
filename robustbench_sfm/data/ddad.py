"""DDAD in the DGP layout, read directly from its JSON (no `dgp` dependency).

<root>/ddad.json lists scene JSON files per split ("0" train, "1" val); each
scene folder holds scene_<sha>.json (datums + samples), rgb/CAMERA_xx/*.png,
point_cloud/LIDAR/*.npz (entry `data`: X, Y, Z, ...) and calibration/<key>.json
(names, intrinsics fx/fy/cx/cy, extrinsics). No depth maps are shipped: GT is
the LiDAR projected into the camera as DGP does it (pinhole K only, pixel
coordinates truncated, 0 <= u < W, 0 <= v < H, z > 0, last write wins).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import InputError
from .images import read_rgb
from .sample import Sample, to_tensor_image

SPLIT_IDS = {"train": "0", "val": "1", "test": "1", "robust11": "1"}
# the 11 validation scenes of the seed paper's robustness study
ROBUST11 = ("000151", "000154", "000156", "000167", "000174", "000177", "000179", "000184", "000192", "000194",
            "000195")


def _json(path: Path) -> Any:
    if not path.is_file():
        raise InputError(f"DDAD file {path} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from None


def pose_matrix(pose: dict, where: str) -> np.ndarray:
    """DGP Pose {translation {x,y,z}, rotation {qw,qx,qy,qz}} -> 4x4."""
    try:
        t, q = pose["translation"], pose["rotation"]
        w, x, y, z = (float(q.get(k, 0.0)) for k in ("qw", "qx", "qy", "qz"))
        tx, ty, tz = (float(t.get(k, 0.0)) for k in ("x", "y", "z"))
    except (KeyError, TypeError, AttributeError):
        raise InputError(f"{where}: malformed pose (needs translation x/y/z and rotation qw/qx/qy/qz)") from None
    n = np.sqrt(w * w + x * x + y * y + z * z)
    if n == 0:
        raise InputError(f"{where}: zero quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = [tx, ty, tz]
    return m


def project_lidar(points_world: np.ndarray, cam_to_world: np.ndarray, K: np.ndarray, shape) -> np.ndarray:
    """DGP generate_depth_map: depth[v, u] = z of the world points in the camera."""
    h, w = shape
    world_to_cam = np.linalg.inv(cam_to_world)
    pc = points_world @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (pc @ K.T)[:, :2] / z[:, None]
    ok = np.isfinite(uv).all(axis=1)
    uv, z = uv[ok].astype(np.int64), z[ok]  # truncation, as DGP's astype(int)
    keep = (uv[:, 0] >= 0) & (uv[:, 1] >= 0) & (uv[:, 0] < w) & (uv[:, 1] < h) & (z > 0)
    depth = np.zeros((h, w), dtype=np.float32)
    depth[uv[keep, 1], uv[keep, 0]] = z[keep]
    return depth


def load_lidar(path: Path) -> np.ndarray:
    if not path.is_file():
        raise InputError(f"DDAD point cloud {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as f:
            if "data" not in f:
                raise InputError(f"{path}: no 'data' entry (expected X, Y, Z, INTENSITY)")
            data = f["data"]
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot read DDAD point cloud {path}: {exc}") from exc
    if data.dtype.names:  # a structured array with named fields
        return np.stack([data[n] for n in ("X", "Y", "Z")], axis=1).astype(np.float64)
    if data.ndim != 2 or data.shape[1] < 3:
        raise InputError(f"{path}: 'data' must be Nx3 or more (X, Y, Z, ...), got {data.shape}")
    return data[:, :3].astype(np.float64)


class DDADDataset(torch.utils.data.Dataset):
    """Front camera frames of the chosen split with LiDAR-projected GT depth
    (0-200 m protocol), GT poses and ±1 neighbours within each scene."""

    name = "ddad"
    protocol = "ddad"

    def __init__(self, root: str | Path, split: str = "val", *, camera: str = "CAMERA_01", lidar: str = "LIDAR"):
        root = Path(root)
        if not (root / "ddad.json").exists() and (root / "ddad_train_val" / "ddad.json").exists():
            root = root / "ddad_train_val"
        self.root, self.split, self.camera, self.lidar = root, split, camera, lidar
        if split not in SPLIT_IDS:
            from ..errors import unknown_name

            raise unknown_name("DDAD split", split, SPLIT_IDS)
        index_path = root / "ddad.json"
        index = _json(index_path)
        try:
            files = index["scene_splits"][SPLIT_IDS[split]]["filenames"]
        except (KeyError, TypeError):
            raise InputError(f"{index_path}: no scene_splits[{SPLIT_IDS[split]!r}].filenames list") from None
        if split == "robust11":
            files = [f for f in files if Path(f).parts[0] in ROBUST11]
        self.items: list[dict] = []
        self.scene_files = [root / f for f in files]
        for f in self.scene_files:
            self._add_scene(f)
        if not self.items:
            raise InputError(f"{index_path}: split {split!r} has no {camera} frames")

    def _add_scene(self, scene_path: Path) -> None:
        scene = _json(scene_path)
        folder = scene_path.parent
        try:
            datums = {d["key"]: d for d in scene["data"]}
            samples = sorted(scene["samples"], key=lambda s: int(s["id"]["timestamp"]))
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{scene_path}: expected 'data' (datums with keys) and 'samples' with "
                             "id.timestamp") from None
        frames = []
        for k, sample in enumerate(samples):
            cam = lid = None
            for key in sample.get("datum_keys", []):
                d = datums.get(key)
                if d is None:
                    raise InputError(f"{scene_path}: sample {k} refers to unknown datum key {key!r}")
                name = d["id"]["name"]
                if name == self.camera:
                    cam = d
                elif name == self.lidar:
                    lid = d
            if cam is None:
                continue
            calib_key = sample.get("calibration_key")
            image = cam["datum"].get("image")
            if image is None:
                raise InputError(f"{scene_path}: datum {cam['key']} of {self.camera} is not an image")
            frames.append({
                "scene": folder.name, "folder": folder, "timestamp": str(cam["id"]["timestamp"]),
                "image": folder / image["filename"],
                "pose": pose_matrix(image.get("pose", {"translation": {}, "rotation": {"qw": 1}}),
                                    f"{scene_path} {cam['key']}"),
                "lidar": None if lid is None else folder / lid["datum"]["point_cloud"]["filename"],
                "lidar_pose": None if lid is None else pose_matrix(
                    lid["datum"]["point_cloud"].get("pose", {"translation": {}, "rotation": {"qw": 1}}),
                    f"{scene_path} {lid['key']}"),
                "calibration": folder / "calibration" / f"{calib_key}.json",
            })
        for i, fr in enumerate(frames):
            fr["prev"] = frames[i - 1]["image"] if i > 0 else None
            fr["next"] = frames[i + 1]["image"] if i + 1 < len(frames) else None
            fr["prev_pose"] = frames[i - 1]["pose"] if i > 0 else None
            fr["next_pose"] = frames[i + 1]["pose"] if i + 1 < len(frames) else None
        self.items += frames

    def intrinsics(self, calib_path: Path) -> np.ndarray:
        calib = _json(calib_path)
        try:
            i = calib["names"].index(self.camera)
            intr = calib["intrinsics"][i]
            fx, fy, cx, cy = (float(intr[k]) for k in ("fx", "fy", "cx", "cy"))
        except (KeyError, ValueError, IndexError, TypeError):
            raise InputError(f"{calib_path}: no pinhole intrinsics (fx, fy, cx, cy) for {self.camera}") from None
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])

    def depth(self, item: dict, shape) -> np.ndarray | None:
        if item["lidar"] is None:
            return None
        points = load_lidar(item["lidar"])
        world = points @ item["lidar_pose"][:3, :3].T + item["lidar_pose"][:3, 3]
        return project_lidar(world, item["pose"], self.intrinsics(item["calibration"]), shape)

    def __len__(self) -> int:
        return len(self.items)

    def sample_id(self, idx: int) -> str:
        return f"ddad/{self.items[idx]['scene']}/{self.items[idx]['timestamp']}"

    def files(self) -> list[Path]:
        """Every file the split's samples read (index, scenes, images, LiDAR, calibration)."""
        out = {self.root / "ddad.json", *self.scene_files}
        for it in self.items:
            out.update(p for p in (it["image"], it["prev"], it["next"], it["lidar"], it["calibration"]) if p)
        return sorted(out)

    def __getitem__(self, idx: int) -> Sample:
        it = self.items[idx]
        image = read_rgb(it["image"])
        context, context_pose = {}, {}
        for off, key in ((-1, "prev"), (1, "next")):
            if it[key] is not None:
                context[off] = to_tensor_image(read_rgb(it[key]))
                context_pose[off] = torch.from_numpy(it[f"{key}_pose"].copy())
        depth = self.depth(it, image.shape[:2])
        return Sample(
            id=self.sample_id(idx),
            image=to_tensor_image(image),
            K=torch.tensor(self.intrinsics(it["calibration"]), dtype=torch.float32),
            context=context,
            depth_gt=None if depth is None else torch.from_numpy(depth)[None],
            pose_gt=torch.from_numpy(it["pose"].copy()),
            context_pose_gt=context_pose,
            sequence=it["scene"],
        )
