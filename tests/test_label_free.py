"""Label-free robustness (`--reference clean-prediction`): footage without depth still says how much the
depth, the ego-motion and K change when the picture gets worse, measured against the model's own clean
prediction (measure/reference.py), never ranked or gated as a ground-truth number."""
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import md_table, run_cli
from PIL import Image

import robustbench_sfm as rb
from robustbench_sfm import results as R
from robustbench_sfm.cli import main
from robustbench_sfm.data.synthetic import SyntheticDataset
from robustbench_sfm.errors import InputError
from robustbench_sfm.harness import benchmark


@pytest.fixture(scope="module")
def frames():
    """Eight consecutive synthetic frames (96x320) as uint8 arrays: photos with no label beside them."""
    ds = SyntheticDataset("odom")
    return [(ds[i].image.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8) for i in range(8)]


def photo_folder(root: Path, frames, pad_to: int | None = None) -> Path:
    """images/ only; ``pad_to``: each frame centred in a taller grey canvas (another aspect ratio)."""
    (root / "images").mkdir(parents=True)
    for i, f in enumerate(frames):
        if pad_to:
            canvas = np.full((pad_to, f.shape[1], 3), 128, np.uint8)
            top = (pad_to - f.shape[0]) // 2
            canvas[top: top + f.shape[0]] = f
            f = canvas
        Image.fromarray(f).save(root / "images" / f"{i:04d}.png")
    return root


def cards_of(results: Path) -> dict:
    return {c["perturbation"]["name"]: c for c in R.load_cards_list(results)}


def test_photos_without_depth_give_sixteen_stability_cards_a_report_and_a_page(tmp_path, frames):
    root = photo_folder(tmp_path / "photos", frames[:4], pad_to=180)  # 16:9 photos, a 96x320 model
    r = run_cli(["run", "--model", "tt_deit", "--checkpoint", "demo", "--suite", "corruptions",
                 "--data", f"folder:{root}", "--results", str(tmp_path / "r"), "--quiet"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stderr.count("centre-cropped to the model's aspect 3.33 (320x180 -> 320x96") == 1, r.stderr
    assert "µ stability RMSE natural" in r.stdout and "stability_rmse" in r.stdout
    cards = cards_of(tmp_path / "r")
    assert len(cards) == 16
    for c in cards.values():
        assert c["protocol"]["reference"] == "clean-prediction"
        assert "rmse" not in c["metrics"] and c["metrics"]["stability_rmse"] is not None
        assert set(c["per_image"]["metrics"]) >= {"stability_rmse", "stability_abs_rel", "stability_a1"}
    clean = cards["clean"]["metrics"]
    # the clean prediction against itself (float32 round-off of the median scaling)
    assert clean["stability_rmse"] < 1e-6 and clean["stability_abs_rel"] < 1e-6 and clean["stability_a1"] == 1.0
    assert cards["gaussian_noise"]["metrics"]["stability_abs_rel"] > 0.01  # noise moves the depth
    out = tmp_path / "rep"
    assert main(["report", "--results", str(tmp_path / "r"), "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    assert "label-free" in md and "µ stability RMSE natural" in md and "clean RMSE" not in md
    assert "Label-free" in (out / "index.html").read_text()


def test_a_photo_of_another_aspect_is_centre_cropped_to_the_model_and_resize_stretches_it(tmp_path, frames):
    """A 96x320 frame inside a 160x320 canvas, cropped to the model's 96x320 aspect, is that frame: its
    cards equal the unpadded folder's. Stretched (--fit resize), the network sees another picture."""
    plain = photo_folder(tmp_path / "plain", frames[:3])
    padded = photo_folder(tmp_path / "padded", frames[:3], pad_to=160)
    kw = dict(suite="corruptions", corruptions="fog", checkpoint="demo", progress=False)
    a = benchmark("monodepth2", data=f"folder:{plain}", results=str(tmp_path / "a"), **kw)
    b = benchmark("monodepth2", data=f"folder:{padded}", results=str(tmp_path / "b"), **kw)
    c = benchmark("monodepth2", data=f"folder:{padded}", results=str(tmp_path / "c"), fit="resize", **kw)
    for m in ("stability_rmse", "stability_abs_rel"):
        assert list(a[m]) == pytest.approx(list(b[m]), abs=1e-9)
    assert abs(float(c.loc[c["perturbation"] == "fog", "stability_abs_rel"].iloc[0])
               - float(a.loc[a["perturbation"] == "fog", "stability_abs_rel"].iloc[0])) > 1e-4
    ka = next(iter(cards_of(tmp_path / "b").values()))["dataset"]["name"]
    kc = next(iter(cards_of(tmp_path / "c").values()))["dataset"]["name"]
    assert ka != kc and "crop" in ka and "resize" in kc  # the fit is part of the data's identity
    with pytest.raises(InputError, match="split 'train'"):
        benchmark("monodepth2", data=f"folder:{plain}", split="train", results=str(tmp_path / "d"), **kw)


def test_stability_does_not_depend_on_the_model_s_own_depth_scale(tmp_path, frames):
    """A monocular model's depth has no scale: the same network times 10 is equally stable."""
    root = photo_folder(tmp_path / "p", frames[:3])
    base = rb.create_model("monodepth2")

    def scaled(k):
        return rb.CallableAdapter(lambda x: k * base.depth(x), input_size=base.input_size, name=f"x{k}",
                                  fingerprint=f"scaled-{k}")

    outs = [benchmark(scaled(k), "corruptions", f"folder:{root}", corruptions="gaussian_noise,fog",
                      results=str(tmp_path / f"r{k}"), progress=False) for k in (1, 10)]
    for m in ("stability_rmse", "stability_abs_rel", "stability_a1"):
        assert list(outs[0][m]) == pytest.approx(list(outs[1][m]), rel=1e-5, abs=1e-6)


def test_a_label_based_attack_is_refused_label_free_and_a_label_free_one_hurts(tmp_path, frames):
    root = photo_folder(tmp_path / "p", frames[:2])
    for suite in ("pgd-gt", "worst-case"):
        with pytest.raises(InputError, match=r"uses labels \(.*(pgd_gt|worst_case).*label-free"):
            benchmark("monodepth2", suite, f"folder:{root}", checkpoint="demo", eps="4", limit=2,
                      results=str(tmp_path / "x"), progress=False)
    df = benchmark("monodepth2", "pgd", f"folder:{root}", checkpoint="demo", eps="4", limit=2,
                   results=str(tmp_path / "r"), progress=False)
    attacked = df[df["perturbation"] == "pgd"].iloc[0]
    assert attacked["stability_rmse"] > 0.05, "the paper's PGD (a label-free loss) must move the depth"
    card = cards_of(tmp_path / "r")["pgd"]
    assert card["checks"]["beats_random_noise"]["ok"], card["checks"]


def test_pose_drift_from_the_clean_trajectory_without_gt_poses(tmp_path, frames):
    root = photo_folder(tmp_path / "seq", frames)  # no poses.txt: nothing but the frames' order
    df = benchmark("monodepth2", "corruptions", f"folder:{root}", checkpoint="demo",
                   corruptions="gaussian_noise", results=str(tmp_path / "r"), progress=False)
    by = df.set_index("perturbation")
    assert by.loc["clean", "stability_ate"] < 1e-9
    assert by.loc["gaussian_noise", "stability_ate"] > 0.0
    card = cards_of(tmp_path / "r")["gaussian_noise"]
    assert card["pose"]["reference"] == "the model's trajectory on the clean frames" and card["pose"]["pairs"] == 7
    # drift in units of the clean path's own step: the same pose network with translations x10 drifts alike
    base = rb.load_model("monodepth2")[0]  # its demo weights, as benchmark() opened them above

    def pose10(target, source):
        T = base.pose(target, source).clone()
        T[:, :3, 3] *= 10
        return T

    tenfold = rb.CallableAdapter(base.depth, pose=pose10, input_size=base.input_size, name="x10",
                                 modules=[base.depth_net, base.pose_net], fingerprint="pose-x10")
    df10 = benchmark(tenfold, "corruptions", f"folder:{root}", corruptions="gaussian_noise",
                     results=str(tmp_path / "r10"), progress=False).set_index("perturbation")
    assert df10.loc["gaussian_noise", "stability_ate"] == pytest.approx(by.loc["gaussian_noise", "stability_ate"],
                                                                        rel=1e-4)


def test_intrinsics_are_compared_with_those_predicted_from_clean_frames(tmp_path, frames):
    root = photo_folder(tmp_path / "p", frames[:3])
    base = rb.create_model("monodepth2")

    def intrinsics(target, source):  # a K that reads the picture: brighter frames, longer focal length
        f = 100.0 + 50.0 * target.mean(dim=(1, 2, 3))
        K = torch.zeros(len(target), 3, 3)
        K[:, 0, 0], K[:, 1, 1], K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = f, f, 160.0, 48.0, 1.0
        return K

    model = rb.CallableAdapter(base.depth, intrinsics=intrinsics, input_size=base.input_size, name="k",
                               fingerprint="k-model")
    df = benchmark(model, "corruptions", f"folder:{root}", corruptions="brightness", results=str(tmp_path / "r"),
                   progress=False).set_index("perturbation")
    assert abs(df.loc["clean", "stability_fx_err"]) < 1e-4
    assert df.loc["brightness", "stability_fx_err"] > 1.0  # % of the clean K: brighter, longer


def test_ground_truth_and_label_free_cards_never_share_a_table_and_compare_and_gate_take_them(tmp_path):
    kw = dict(suite="corruptions", corruptions="fog,gaussian_noise", limit=4, progress=False,
              results=str(tmp_path / "r"))
    gt = benchmark("monodepth2", **kw)
    lf = benchmark("monodepth2", reference="clean-prediction", **kw)
    benchmark("tt_deit", reference="clean-prediction", **kw)
    assert not set(gt["key"]) & set(lf["key"]) and "rmse" in gt and "stability_rmse" in lf
    out = tmp_path / "rep"
    assert main(["report", "--results", str(tmp_path / "r"), "--out", str(out)]) == 0
    md = (out / "leaderboard.md").read_text()
    gt_part, lf_part = md.split("## Synthetic world, split test, 96×320, label-free")
    assert "tt\\_deit" in lf_part and "tt\\_deit" not in gt_part  # only its label-free cards: not on the GT board
    assert "Label-free: every number" in lf_part and "Label-free: every number" not in gt_part
    assert "stability RMSE" in lf_part and "stability" not in md_table(gt_part, "corruptions")
    r = run_cli(["compare", "--results", str(tmp_path / "r"), "monodepth2", "tt_deit", "--format", "json"])
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["metric"] == "stability_rmse" and {row["perturbation"] for row in res["rows"]} == {
        "clean", "fog", "gaussian_noise"}
    base = tmp_path / "b.json"
    assert main(["check", "--results", str(tmp_path / "r"), "--save-baseline", str(base)]) == 0
    held = {m for e in json.loads(base.read_text())["entries"] for m in e["metrics"]}
    assert {"stability_rmse", "stability_a1", "rmse"} <= held
    fog = next(p for p in R.iter_card_files(tmp_path / "r") if p.name.startswith("fog")
               and json.loads(p.read_text())["protocol"].get("reference") == "clean-prediction")
    from robustbench_sfm.cards import decode, encode

    card = json.loads(fog.read_text())  # the model got worse: its depth moves 1.5 times as far under fog
    card["metrics"]["stability_rmse"] *= 1.5
    pi = card["per_image"]["metrics"]
    pi["stability_rmse"] = encode(decode(pi["stability_rmse"]) * 1.5)
    fog.write_text(json.dumps(card))
    r = run_cli(["check", "--results", str(tmp_path / "r"), "--baseline", str(base)])
    assert r.returncode == 1 and "stability_rmse" in r.stdout, r.stdout[-2000:]


def test_on_the_demo_label_free_robustness_ranks_the_nine_models_as_ground_truth_does():
    """The committed demo holds the nine models' corruption cards against GT and against their own clean
    prediction, on the same 200 images: the two rankings agree, resolved (docs/PROTOCOLS.md §13.3), and the
    models built to resist noise are seen to be more stable under it, as GT sees them more accurate."""
    import pandas as pd
    from conftest import ROOT

    from robustbench_sfm.cards import flatten_card
    from robustbench_sfm.measure.reference import scored_names
    from robustbench_sfm.reporting.evidence import Evidence
    from robustbench_sfm.reporting.stability_agreement import rank_agreement
    from robustbench_sfm.reporting.table_cells import row_label
    from robustbench_sfm.reporting.tables import attach_intervals
    from robustbench_sfm.reporting.validity import validity_table

    cards = [c for c in R.load_cards_list(ROOT / "reports" / "demo" / "results") if c["dataset"]["split"] == "test"]
    a = rank_agreement(cards, "abs_rel")
    assert a is not None and len(a.models) == 9 and a.n_images == 200
    assert a.rho > 0 and a.resolved, a.text()
    free = [scored_names(c) for c in cards if c["protocol"].get("reference") == "clean-prediction"]
    df = pd.DataFrame([flatten_card(c) for c in free])  # stability metrics under the GT names (scored_names)
    df["row"] = row_label(df)
    t = attach_intervals(validity_table(df), Evidence(free, 2000))
    verdicts = t.attrs["verdicts"]
    for model in ("monodepth2_noise_aug", "monodepth2_prefilter"):
        (row,) = [r for r in verdicts if r.startswith(model)]
        assert verdicts[row].startswith("noise: seen"), verdicts[row]
