"""`rbsfm export-corrupted` writes exactly the images the harness scores."""
import json

import numpy as np
import torch
from PIL import Image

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
