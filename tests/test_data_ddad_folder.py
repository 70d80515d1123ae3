"""DDAD (DGP JSON layout, LiDAR .npz) and folder loaders on fixtures built here."""
import json
import math

import numpy as np
import pytest
import torch
from PIL import Image

from robustbench_sfm.data import open_dataset
from robustbench_sfm.data.ddad import ROBUST11, pose_matrix
from robustbench_sfm.errors import InputError

H, W = 80, 100
K = {"fx": 100.0, "fy": 100.0, "cx": 50.0, "cy": 40.0, "skew": 0.0, "k1": 0.0, "fov": 0.0}


def pose(t=(0, 0, 0), yaw=0.0):
    # rotation about the camera's y axis by `yaw`, as a quaternion
    return {"translation": dict(zip("xyz", map(float, t), strict=True)),
            "rotation": {"qw": math.cos(yaw / 2), "qx": 0.0, "qy": math.sin(yaw / 2), "qz": 0.0}}


def write_scene(root, name, points, n=3):
    scene = root / name
    (scene / "rgb" / "CAMERA_01").mkdir(parents=True)
    (scene / "point_cloud" / "LIDAR").mkdir(parents=True)
    (scene / "calibration").mkdir()
    data, samples = [], []
    for i in range(n):
        ts = str(1000 + 100 * i)
        img = f"rgb/CAMERA_01/{ts}.png"
        Image.fromarray(np.full((H, W, 3), 20 * i, np.uint8)).save(scene / img)
        pc = f"point_cloud/LIDAR/{ts}.npz"
        np.savez(scene / pc, data=np.asarray(points, np.float32))
        data.append({"id": {"name": "CAMERA_01", "timestamp": ts, "index": str(i), "log": ""}, "key": f"cam{i}",
                     "datum": {"image": {"filename": img, "height": H, "width": W, "channels": 3,
                                         "pose": pose((0, 0, 2.0 * i)), "annotations": {}, "metadata": {}}},
                     "next_key": "", "prev_key": ""})
        data.append({"id": {"name": "LIDAR", "timestamp": ts, "index": str(i), "log": ""}, "key": f"lid{i}",
                     "datum": {"point_cloud": {"filename": pc, "point_format": ["X", "Y", "Z", "INTENSITY"],
                                               "pose": pose((0, 0, 2.0 * i)), "annotations": {}, "metadata": {}}},
                     "next_key": "", "prev_key": ""})
        samples.append({"id": {"timestamp": ts, "index": str(i), "log": "", "name": ""},
                        "datum_keys": [f"lid{i}", f"cam{i}"], "calibration_key": "calib0", "metadata": {}})
    (scene / "scene_abc123.json").write_text(json.dumps({"name": name, "data": data, "samples": samples[::-1]}))
    (scene / "calibration" / "calib0.json").write_text(json.dumps(
        {"names": ["LIDAR", "CAMERA_01"], "intrinsics": [dict(K, fx=0.0), K],
         "extrinsics": [pose(), pose()]}))
    return f"{name}/scene_abc123.json"


POINTS = [
    [1.0, 0.5, 10.0, 1.0],    # u = 100*1/10 + 50 = 60, v = 100*0.5/10 + 40 = 45, z = 10
    [1.09, 0.59, 10.0, 1.0],  # u = 60.9, v = 45.9: truncated to the same pixel; last write wins
    [-9.0, 0.0, 10.0, 1.0],   # u = -40: outside
    [0.0, 0.0, -5.0, 1.0],    # behind the camera
    [2.0, -1.0, 20.0, 1.0],   # u = 60, v = 35, z = 20
]


def write_ddad(root):
    files = [write_scene(root, "000151", POINTS), write_scene(root, "000003", POINTS)]
    (root / "ddad.json").write_text(json.dumps(
        {"scene_splits": {"0": {"filenames": []}, "1": {"filenames": files}}}))
    return root


def test_ddad_lidar_projection_and_poses(tmp_path):
    root = write_ddad(tmp_path)
    ds = open_dataset(f"ddad:{root}", "val")
    assert len(ds) == 6 and ds.protocol == "ddad"
    s = ds[1]  # scene 000151, the middle frame (samples are sorted by timestamp)
    assert s.id == "ddad/000151/1100"
    d = s.depth_gt[0]
    assert float(d[45, 60]) == pytest.approx(10.0) and float(d[35, 60]) == pytest.approx(20.0)
    assert int((d > 0).sum()) == 2
    assert torch.allclose(s.K, torch.tensor([[100.0, 0, 50], [0, 100, 40], [0, 0, 1]]))
    assert s.pose_gt[2, 3] == pytest.approx(2.0)
    assert sorted(s.context) == [-1, 1] and s.context_pose_gt[1][2, 3] == pytest.approx(4.0)
    assert sorted(ds[0].context) == [1]


def test_ddad_lidar_pose_moves_points(tmp_path):
    root = write_ddad(tmp_path)
    scene = json.loads((root / "000151/scene_abc123.json").read_text())
    for d in scene["data"]:
        if d["id"]["name"] == "LIDAR":
            d["datum"]["point_cloud"]["pose"] = pose((0, 0, float(d["id"]["index"]) * 2.0 + 10.0))
    (root / "000151/scene_abc123.json").write_text(json.dumps(scene))
    d = open_dataset(f"ddad:{root}", "val")[0].depth_gt[0]
    assert float(d[int(40 + 100 * 0.5 / 20), int(50 + 100 / 20)]) == pytest.approx(20.0)  # now 10 m farther


def test_ddad_robust11_split(tmp_path):
    root = write_ddad(tmp_path)
    ds = open_dataset(f"ddad:{root}", "robust11")
    assert "000151" in ROBUST11 and {i["scene"] for i in ds.items} == {"000151"}


def test_quaternion_pose():
    m = pose_matrix(pose((1, 2, 3), yaw=math.pi / 2), "test")
    assert np.allclose(m[:3, :3], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    assert np.allclose(m[:3, 3], [1, 2, 3])


def test_ddad_malformed_json_is_named(tmp_path):
    root = write_ddad(tmp_path)
    (root / "000003/scene_abc123.json").write_text('{"data": [')
    with pytest.raises(InputError, match=r"000003/scene_abc123.json: malformed JSON at line 1"):
        open_dataset(f"ddad:{root}", "val")
    (root / "ddad.json").write_text(json.dumps({"scene_splits": {}}))
    with pytest.raises(InputError, match="ddad.json: no scene_splits"):
        open_dataset(f"ddad:{root}", "val")


# ---------------------------------------------------------------- folder
def write_folder(root, with_k=True):
    (root / "images").mkdir(parents=True)
    (root / "depth").mkdir()
    for i in range(3):
        Image.fromarray(np.full((H, W, 3), 30 * i, np.uint8)).save(root / "images" / f"f{i:03d}.png")
    np.save(root / "depth" / "f000.npy", np.full((H, W), 7.0, np.float32))
    Image.fromarray(np.full((H, W), 1280, np.uint16)).save(root / "depth" / "f001.png")
    if with_k:
        (root / "K.txt").write_text("90 0 50\n0 91 40\n0 0 1\n")
    (root / "poses.txt").write_text("".join(f"1 0 0 0 0 1 0 0 0 0 1 {i}\n" for i in range(3)))
    return root


def test_folder_dataset(tmp_path):
    root = write_folder(tmp_path / "mine")
    ds = open_dataset(f"folder:{root}")
    assert len(ds) == 3
    a, b, c = ds[0], ds[1], ds[2]
    assert a.id == "folder/f000" and float(a.depth_gt.mean()) == 7.0
    assert float(b.depth_gt.mean()) == pytest.approx(5.0)  # 1280 / 256
    assert c.depth_gt is None
    assert sorted(b.context) == [-1, 1] and b.pose_gt[2, 3] == 1.0
    assert float(a.K[1, 1]) == 91.0


def test_folder_without_k_uses_kitti_average(tmp_path):
    root = write_folder(tmp_path / "nok", with_k=False)
    with pytest.warns(UserWarning, match="K.txt"):
        ds = open_dataset(f"folder:{root}")
    assert float(ds[0].K[0, 0]) == pytest.approx(0.58 * W)


def test_folder_errors(tmp_path):
    root = write_folder(tmp_path / "bad")
    (root / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(InputError, match="1 poses for 3 images"):
        open_dataset(f"folder:{root}")
    (root / "poses.txt").unlink()
    np.save(root / "depth" / "f002.npy", np.zeros((5, 5), np.float32))
    with pytest.raises(InputError, match="depth for f002.png is 5x5"):
        open_dataset(f"folder:{root}")[2]
    (tmp_path / "empty" / "images").mkdir(parents=True)
    with pytest.raises(InputError, match="no .png or .jpg"):
        open_dataset(f"folder:{tmp_path / 'empty'}")
