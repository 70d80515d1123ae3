"""`rbsfm export-corrupted` writes exactly the images the harness scores."""
import json

import numpy as np
import pytest
import torch
from PIL import Image

from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.measure.inputs import corrupt_images, load_batch
from robustbench_sfm.suites import Perturbation


def test_export_round_trips_to_the_harness_bytes_and_resumes(tmp_path, capsys):
    out = tmp_path / "kitti_c"
    args = ["export-corrupted", "--data", "synthetic", "--limit", "3", "--out", str(out), "--severities", "1,5",
            "--corruptions", "fog,gaussian_noise", "--quiet"]
    assert main(args) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 0 and manifest["size"] == [96, 320] and manifest["severities"] == [1, 5]
    ds = open_dataset("synthetic", "test", size=(96, 320))
    batch = load_batch(ds, [0, 1, 2], (96, 320))
    for name in ("fog", "gaussian_noise"):
        for sev in (1, 5):
            scored = torch.cat([corrupt_images(b, Perturbation("corruption", name, float(sev)), 0, 0) for b in batch])
            ids = [s.id for b in batch for s in b.samples]
            for sid, img in zip(ids, scored, strict=True):
                path = out / name / str(sev) / (sid.split("/", 1)[1] + ".png")
                exported = np.asarray(Image.open(path))
                assert np.array_equal(exported, (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8))
    capsys.readouterr()
    assert main(args) == 0  # resumable: nothing to redo
    assert "exported 0 images (12 already there)" in capsys.readouterr().out


def test_export_refuses_a_folder_of_another_export_before_any_compute(tmp_path, capsys):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"format": "rbsfm-corrupted-export", "seed": 7}))
    assert main(["export-corrupted", "--limit", "1", "--out", str(out), "--severities", "5", "--quiet"]) == 2
    assert "holds another export" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]
    assert main(["export-corrupted", "--out", str(tmp_path / "x"), "--severities", "0"]) == 2
    assert main(["export-corrupted", "--out", str(tmp_path / "x"), "--size", "8x8"]) == 2


# ----------------------------------------------------------------- KITTI raw in, RoboDepth's layout out, and back
def write_real_sized_kitti(root, frames=(69, 70, 71)):
    """A KITTI raw drive as it is on disk: 1242x375 PNGs for both cameras, the
    calibration text files with KITTI's own numbers, float32 velodyne scans
    whose points land in the image, and a Monodepth2-format split file."""
    import numpy as np
    from PIL import Image

    date, drive = "2011_09_26", "2011_09_26_drive_0002_sync"
    (root / date).mkdir(parents=True)
    (root / date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 1.242000e+03 3.750000e+02\n"
        "R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 "
        "7.402527e-03 4.351614e-03 9.999631e-01\n"
        "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 "
        "1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n"
        "P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 "
        "1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03\n")
    (root / date / "calib_velo_to_cam.txt").write_text(
        "calib_time: 15-Mar-2012 11:37:16\n"
        "R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 "
        "9.998621e-01 7.523790e-03 1.480755e-02\nT: -4.069766e-03 -7.631618e-02 -2.717806e-01\n")
    rng = np.random.default_rng(0)
    for cam in ("image_02", "image_03"):
        (root / date / drive / cam / "data").mkdir(parents=True)
        for f in frames:
            img = (rng.random((375, 1242, 3)) * 255).astype(np.uint8)
            Image.fromarray(img).save(root / date / drive / cam / "data" / f"{f:010d}.png")
    (root / date / drive / "velodyne_points" / "data").mkdir(parents=True)
    x, y = np.meshgrid(np.linspace(5, 60, 80), np.linspace(-15, 15, 80))  # a ground plane ahead of the car
    scan = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.7), np.ones(x.size)], 1).astype(np.float32)
    for f in frames:
        scan.tofile(root / date / drive / "velodyne_points" / "data" / f"{f:010d}.bin")
    split = root / "test_files.txt"
    split.write_text("".join(f"{date}/{drive} {f} l\n" for f in frames))
    return split


def test_kitti_raw_exports_to_robodepths_layout_and_scores_back_from_it(tmp_path, capsys):
    from PIL import Image

    from robustbench_sfm.cli import main

    split = write_real_sized_kitti(tmp_path / "kitti")
    kc = tmp_path / "kitti_c"
    assert main(["export-corrupted", "--data", f"kitti:{tmp_path / 'kitti'}", "--split-file", str(split),
                 "--suite", "kitti-c", "--corruptions", "dark,fog", "--severities", "1", "--out", str(kc),
                 "--quiet"]) == 0
    image = kc / "dark" / "1" / "kitti_data" / "2011_09_26" / "2011_09_26_drive_0002_sync" / "image_02" / "data"
    assert sorted(p.name for p in image.iterdir()) == ["0000000069.png", "0000000070.png", "0000000071.png"]
    assert Image.open(image / "0000000069.png").size == (640, 192)  # RoboDepth's corrupted size
    assert json.loads((kc / "manifest.json").read_text())["split_file_sha256"]
    common = ["--model", "monodepth2", "--checkpoint", "demo", "--data", f"kitti:{tmp_path / 'kitti'}",
              "--split-file", str(split), "--suite", "kitti-c", "--corruptions", "dark,fog", "--severities", "1",
              "--quiet"]
    # the harness corrupts at the model's input size (the demo's 96x320): an export at that size scores back
    # exactly what the harness scores on the fly (RoboDepth's 640x192 images are resized first, then scored)
    assert main(["export-corrupted", "--data", f"kitti:{tmp_path / 'kitti'}", "--split-file", str(split),
                 "--suite", "kitti-c", "--corruptions", "dark,fog", "--severities", "1", "--size", "96x320",
                 "--out", str(tmp_path / "kc96"), "--quiet"]) == 0
    assert main(["run", *common, "--corrupted-from", str(kc), "--results", str(tmp_path / "read640")]) == 0
    assert main(["run", *common, "--corrupted-from", str(tmp_path / "kc96"), "--results", str(tmp_path / "read")]) == 0
    assert "mCE (RoboDepth): incomplete" in capsys.readouterr().out
    assert main(["run", *common, "--results", str(tmp_path / "fly")]) == 0
    read = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "read")}
    fly = {c["perturbation"]["name"]: c for c in R.load_cards_list(tmp_path / "fly")}
    assert set(read) == {"clean", "dark", "fog"} and read["clean"]["n_images"] == 3
    for name in ("dark", "fog"):
        assert read[name]["perturbation"]["params"]["stored"].startswith("tree:")
        assert read[name]["metrics"]["rmse"] == pytest.approx(fly[name]["metrics"]["rmse"], rel=1e-6)


def test_a_1024x320_model_reads_robodepths_high_resolution_blur_folders(tmp_path):
    """RoboDepth's archive keeps glass and zoom blur again as `<name>_1024x320/`; its loader reads those for
    1024x320 models. So does --corrupted-from: the card names the folder, and the images it scored are those."""
    import shutil

    import robustbench_sfm as rb
    from robustbench_sfm.data.stored import stored_params
    from robustbench_sfm.suites import Suite

    tree = tmp_path / "kc"
    for size, folder in (("96x320", "glass_blur"), ("320x1024", "glass_blur_1024x320")):
        assert main(["export-corrupted", "--corruptions", "glass_blur", "--severities", "1", "--limit", "1",
                     "--size", size, "--out", str(tmp_path / size), "--quiet"]) == 0
        shutil.copytree(tmp_path / size / "glass_blur", tree / folder)
    ids = ["synthetic/" + p.relative_to(tree / "glass_blur" / "1").with_suffix("").as_posix()
           for p in (tree / "glass_blur" / "1").rglob("*.png")]
    high, where = stored_params(str(tree), [("glass_blur", 1.0)], ids, (320, 1024))[("glass_blur", 1.0)]
    low, _ = stored_params(str(tree), [("glass_blur", 1.0)], ids, (192, 640))[("glass_blur", 1.0)]
    assert where == {"stored_root": str(tree.resolve())}  # where a job reads them: a locator, never on a card
    assert high["stored_folder"] == "glass_blur_1024x320" and "stored_folder" not in low
    assert high["stored"] != low["stored"]

    seen = []

    def depth(images):  # remembers the resolution of what it was given: the 1024x320 images, resized to it
        seen.append(tuple(images.shape[-2:]))
        return 5.0 + images.mean(dim=1, keepdim=True)

    model = rb.CallableAdapter(depth=depth, input_size=(320, 1024), name="hr", fingerprint="hr-1")
    suite = Suite("g", "1", "glass", (Perturbation("corruption", "glass_blur", 1.0),))
    df = rb.benchmark(model, suite, limit=1, corrupted_from=str(tree), results=str(tmp_path / "r"), progress=False)
    card = next(c for c in R.load_cards_list(tmp_path / "r") if c["key"] == df["key"].iloc[0])
    assert card["perturbation"]["params"]["stored_folder"] == "glass_blur_1024x320"
    assert card["perturbation"]["params"]["stored"] == high["stored"] and (320, 1024) in seen
