"""What the attacks do to the demo models' depth: RMSE against GT on 8
synthetic test images spread over the split, clean vs the paper's `pgd`
(appearance loss, clean comparison images), the label-based `pgd_gt`, the
flip attacks (RMSE to GT and to their target), and uniform noise of eps 16;
plus the attack time per PGD iteration per image.

    python benchmarks/bench_attack_effect.py [--models monodepth2,tc,tt_deit,tt_pvt] [--images 8]

Demo checkpoints are trained first when missing (minutes each).
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

import robustbench_sfm as rb
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.losses import LossConfig
from robustbench_sfm.measure.depth_scoring import protocol_of
from robustbench_sfm.measure.passes import run_perturbation
from robustbench_sfm.suites import CLEAN, FLIP_PARAMS, PGD_GT_PARAMS, PGD_PARAMS, Perturbation
from robustbench_sfm.training.demo_zoo import demo_checkpoint

EPS = (1.0, 4.0, 16.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", default="monodepth2,tc,tt_deit,tt_pvt")
    ap.add_argument("--images", type=int, default=8)
    args = ap.parse_args()
    torch.manual_seed(0)
    ds = open_dataset("synthetic", "test")
    proto = protocol_of(ds)
    idx = [int(i) for i in np.linspace(0, len(ds) - 1, args.images).round()]
    perts = [CLEAN] + [Perturbation("attack", n, e, prm) for n, prm in (("pgd", PGD_PARAMS), ("pgd_gt", PGD_GT_PARAMS))
                       for e in EPS] + [Perturbation("attack", n, 4.0, FLIP_PARAMS) for n in ("flip_h", "flip_v")]
    head = (["model", "clean"] + [f"pgd {e:g}" for e in EPS] + [f"pgd_gt {e:g}" for e in EPS]
            + ["flip_h 4 (GT / target before→after)", "flip_v 4 (GT / target before→after)", "noise 16",
               "s / iter / img"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in args.models.split(","):
        model = rb.create_model(name, checkpoint=str(demo_checkpoint(name)))
        loss = LossConfig(upsample="nearest" if model.config()["depth"]["type"] == "mt" else "bilinear")
        cells, per_iter, noise16 = {}, [], None
        for p in perts:
            out = run_perturbation(model, ds, idx, p, protocol=proto, batch_size=4, seed=0, device="cpu",
                                   workers=0, loss_config=loss)
            rmse = out.metrics["rmse"]
            if p.kind == "attack":
                per_iter.append(out.seconds / (out.attack["iterations"] * len(idx)))
                c = out.checks
                flag = "" if not out.flags else " ⚑"
                if p.name.startswith("flip"):
                    r = c["reaches_target"]
                    cells[p.label] = f"{rmse:.2f} / {r['target_rmse_before']:.2f}→{r['target_rmse_after']:.2f}{flag}"
                else:
                    cells[p.label] = f"{rmse:.2f}{flag}"
                if p.name == "pgd_gt" and p.level == 16.0:
                    noise16 = c["beats_uniform_noise"]["rmse_noise"]
            else:
                cells["clean"] = f"{rmse:.2f}"
        row = [name, cells["clean"]] + [cells[f"pgd@{e:g}"] for e in EPS] + [cells[f"pgd_gt@{e:g}"] for e in EPS]
        row += [cells["flip_h@4"], cells["flip_v@4"], f"{noise16:.2f}", f"{np.median(per_iter):.3f}"]
        lines.append("| " + " | ".join(row) + " |")
        print(lines[-1], flush=True)
    print(f"\n{len(idx)} synthetic test images {idx}; ⚑ = a failed effect check on that card")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
