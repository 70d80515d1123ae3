"""KITTI raw and odometry loaders on tiny trees built here in the exact
on-disk formats (calib text, float32 velodyne bins, split files, poses text),
checked against hand-computed projections."""
import numpy as np
import pytest
import torch
from PIL import Image

from robustbench_sfm.data import open_dataset
from robustbench_sfm.data.kitti import read_calib_file, velodyne_depth
from robustbench_sfm.errors import InputError

W, H = 60, 40
FX = FY = 50.0
CX, CY = 30.0, 20.0
T_VELO = np.array([0.0, -0.08, -0.27])
DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0001_sync"


def velo_point_for(u, v, depth):
    """A velodyne point (x fwd, y left, z up) whose projection lands at pixel
    (u, v) before Monodepth2's `round() - 1`, at LiDAR forward distance `depth`."""
    z_cam = depth + T_VELO[2]
    x_cam = (u - CX) * z_cam / FX
    y_cam = (v - CY) * z_cam / FY
    return [depth, -x_cam, -(y_cam - T_VELO[1]), 0.5]


def write_kitti(root, velo_points, frames=(0, 1, 2), ext="png"):
    date = root / DATE
    date.mkdir(parents=True)
    p2 = f"{FX} 0 {CX} 0 0 {FY} {CY} 0 0 0 1 0"
    p3 = f"{FX} 0 {CX + 1} -27 0 {FY} {CY} 0 0 0 1 0"
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\n"
        f"S_rect_02: {W}.000000e+00 {H}.000000e+00\n"
        "R_rect_00: 1 0 0 0 1 0 0 0 1\n"
        f"P_rect_02: {p2}\nP_rect_03: {p3}\n")
    (date / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\n"
        f"T: {T_VELO[0]} {T_VELO[1]} {T_VELO[2]}\n")
    drive = date / DRIVE
    for cam in ("image_02", "image_03"):
        (drive / cam / "data").mkdir(parents=True)
        for f in frames:
            img = np.full((H, W, 3), 40 * f, np.uint8)
            Image.fromarray(img).save(drive / cam / "data" / f"{f:010d}.{ext}")
    (drive / "velodyne_points" / "data").mkdir(parents=True)
    for f in frames:
        np.asarray(velo_points, np.float32).tofile(drive / "velodyne_points" / "data" / f"{f:010d}.bin")
    return root


POINTS = [
    velo_point_for(30.2, 20.3, 10.0),   # -> pixel (row 19, col 29), depth 10
    velo_point_for(29.8, 19.7, 12.0),   # same pixel, farther: the minimum (10) must win
    velo_point_for(45.0, 30.0, 7.5),    # -> (29, 44), 7.5
    velo_point_for(80.0, 10.0, 9.0),    # outside the image: dropped
    [-5.0, 0.0, 0.0, 1.0],             # behind the sensor (x < 0): dropped
]


def test_velodyne_projection_matches_hand_computation(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    depth = velodyne_depth(root / DATE, root / DATE / DRIVE / "velodyne_points/data/0000000001.bin")
    assert depth.shape == (H, W)
    assert depth[19, 29] == pytest.approx(10.0)
    assert depth[29, 44] == pytest.approx(7.5)
    assert np.count_nonzero(depth) == 2


def test_duplicate_quirk_of_the_linear_index(tmp_path):
    """Monodepth2's sub2ind (row * (W-1) + col - 1) makes (r, W-1) and (r+1, 0)
    "duplicates": the first point's pixel gets the minimum of both."""
    a = velo_point_for(W + 0.1, 5.9, 8.0)   # -> (row 5, col W-1)
    b = velo_point_for(1.1, 6.9, 5.0)       # -> (row 6, col 0)
    root = write_kitti(tmp_path, [a, b])
    d = velodyne_depth(root / DATE, root / DATE / DRIVE / "velodyne_points/data/0000000000.bin")
    assert d[5, W - 1] == pytest.approx(5.0)  # first point's pixel took the minimum
    assert d[6, 0] == pytest.approx(5.0)


def test_calib_parsing_keeps_strings_and_names_bad_lines(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    calib = read_calib_file(root / DATE / "calib_cam_to_cam.txt")
    assert calib["calib_time"].startswith("09-Jan")
    assert calib["P_rect_02"].shape == (12,)
    bad = tmp_path / "bad.txt"
    bad.write_text("R: 1 0 0\nthis line has no colon\n")
    with pytest.raises(InputError, match=r"bad.txt:2: malformed calibration line"):
        read_calib_file(bad)


def test_eigen_split_samples(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    split = tmp_path / "test_files.txt"
    split.write_text(f"{DATE}/{DRIVE} 1 l\n{DATE}/{DRIVE} 0 l\n{DATE}/{DRIVE} 2 r\n")
    ds = open_dataset(f"kitti:{root}", "test", split_file=str(split))
    assert len(ds) == 3
    s = ds[0]
    assert s.id == f"kitti/{DATE}/{DRIVE}/0000000001"
    assert s.image.shape == (3, H, W) and float(s.image[0, 0, 0]) == pytest.approx(40 / 255)
    assert sorted(s.context) == [-1, 1]
    assert torch.allclose(s.K, torch.tensor([[FX, 0, CX], [0, FY, CY], [0, 0, 1]]))
    assert float(s.depth_gt[0, 19, 29]) == pytest.approx(10.0)
    assert sorted(ds[1].context) == [1]  # frame 0: the missing previous frame is dropped, not faked
    assert float(ds[2].K[0, 2]) == CX + 1  # right camera: P_rect_03
    assert ds.protocol == "kitti_eigen"


def test_eigen_benchmark_reads_annotated_png(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    gt_dir = root / DATE / DRIVE / "proj_depth" / "groundtruth" / "image_02"
    gt_dir.mkdir(parents=True)
    gt = np.zeros((H, W), np.uint16)
    gt[10, 20] = 2560  # 10 m
    Image.fromarray(gt).save(gt_dir / "0000000001.png")
    split = tmp_path / "bench.txt"
    split.write_text(f"{DATE}/{DRIVE} 1 l\n")
    ds = open_dataset(f"kitti:{root}", "eigen_benchmark", split_file=str(split))
    assert ds.protocol == "kitti_benchmark"
    assert float(ds[0].depth_gt[0, 10, 20]) == pytest.approx(10.0)


def test_jpg_images_are_found(tmp_path):
    root = write_kitti(tmp_path, POINTS, ext="jpg")
    split = tmp_path / "s.txt"
    split.write_text(f"{DATE}/{DRIVE} 1 l\n")
    assert open_dataset(f"kitti:{root}", split_file=str(split))[0].image.shape == (3, H, W)


@pytest.mark.parametrize("line, match", [
    (f"{DATE}/{DRIVE} 7 l", r"s.txt:2: no image .*0000000007"),
    ("2011_09_26/no_such_drive 1 l", r"s.txt:2: drive folder .* does not exist"),
    (f"{DATE}/{DRIVE} one l", r"s.txt:2: frame index 'one'"),
    (f"{DATE}/{DRIVE} 1 x", r"s.txt:2: side 'x'"),
])
def test_bad_split_lines_name_file_and_line(tmp_path, line, match):
    root = write_kitti(tmp_path, POINTS)
    split = tmp_path / "s.txt"
    split.write_text(f"{DATE}/{DRIVE} 1 l\n{line}\n")
    with pytest.raises(InputError, match=match):
        open_dataset(f"kitti:{root}", split_file=str(split))


def test_kitti_needs_a_split_file(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    with pytest.raises(InputError, match="split file"):
        open_dataset(f"kitti:{root}")


def test_missing_velodyne_is_named(tmp_path):
    root = write_kitti(tmp_path, POINTS)
    (root / DATE / DRIVE / "velodyne_points/data/0000000001.bin").unlink()
    split = tmp_path / "s.txt"
    split.write_text(f"{DATE}/{DRIVE} 1 l\n")
    ds = open_dataset(f"kitti:{root}", split_file=str(split))
    with pytest.raises(InputError, match="velodyne file .*0000000001.bin does not exist"):
        ds[0]


# ---------------------------------------------------------------- odometry
def write_odom(root, n=5, bad_pose_line=None):
    seq = root / "sequences" / "09"
    (seq / "image_2").mkdir(parents=True)
    for i in range(n):
        Image.fromarray(np.full((H, W, 3), 10 * i, np.uint8)).save(seq / "image_2" / f"{i:06d}.png")
    (seq / "calib.txt").write_text(
        "P0: 50 0 30 0 0 50 20 0 0 0 1 0\nP1: 50 0 30 -20 0 50 20 0 0 0 1 0\n"
        "P2: 51 0 31 2 0 52 21 0 0 0 1 0\nP3: 51 0 31 -18 0 52 21 0 0 0 1 0\n"
        "Tr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n")
    (root / "poses").mkdir()
    lines = [f"1 0 0 {0.1 * i} 0 1 0 0 0 0 1 {1.0 * i}" for i in range(n)]
    if bad_pose_line is not None:
        lines[bad_pose_line] = "1 0 0 0 0 1 0 0 0 0 1"
    (root / "poses" / "09.txt").write_text("\n".join(lines) + "\n")
    return root


def test_odometry_sequence(tmp_path):
    root = write_odom(tmp_path)
    ds = open_dataset(f"kitti-odom:{root}", "09")
    assert len(ds) == 5 and ds.sequences() == {"09": [0, 1, 2, 3, 4]}
    s = ds[2]
    assert s.id == "kitti-odom/09/000002"
    assert torch.allclose(s.K, torch.tensor([[51.0, 0, 31], [0, 52, 21], [0, 0, 1]]))
    assert s.pose_gt[:3, 3].tolist() == pytest.approx([0.2, 0.0, 2.0])
    assert sorted(s.context) == [-1, 1] and s.context_pose_gt[1][2, 3] == pytest.approx(3.0)
    assert sorted(ds[0].context) == [1] and sorted(ds[4].context) == [-1]
    assert s.depth_gt is None


def test_odometry_bad_pose_line(tmp_path):
    root = write_odom(tmp_path, bad_pose_line=3)
    with pytest.raises(InputError, match=r"09.txt:4: expected 12 numbers"):
        open_dataset(f"kitti-odom:{root}", "09")


def test_odometry_missing_sequence(tmp_path):
    root = write_odom(tmp_path)
    with pytest.raises(InputError, match="sequence 10"):
        open_dataset(f"kitti-odom:{root}", "test")
