"""What a learned perturbation costs: seconds per optimisation step and per evaluated view, for the patch suite's
texture (Adam under EOT, batch B), the patch-3d suite's texture printed in the scene (a car's rear: rendering each
sample's view with a new placement, Adam through the renderer's lookup) and the uap suite's delta (signed steps,
batch B), on the demo models at the embedded default's size, side by side in one run.

    python benchmarks/bench_patch.py [--models monodepth2,tt_deit] [--batch 8] [--steps 5] [--threads N]

A step is one batch's forward and backward through the model and the pasting; a view is one image patched with
the learned texture and its benign (mid-grey) and random twins predicted, with the region metrics (what a patch
card spends per image; a patch-3d view also renders the image and its neighbours with the object, four textures,
and predicts the pose pair twice). The standard budgets (patch and patch-3d 1,000 x 16, uap 2,000 x 16) follow
from these figures.
"""
from __future__ import annotations

import argparse
import time

import torch

from robustbench_sfm.data.spec import open_split
from robustbench_sfm.harness.plan import plan_run
from robustbench_sfm.measure import uap
from robustbench_sfm.measure.inputs import load_batch
from robustbench_sfm.measure.patch import PatchTally, patch_images
from robustbench_sfm.measure.patch import learn as learn_patch
from robustbench_sfm.measure.patch3d import SCENE_METRICS, scene_images, scenes_of
from robustbench_sfm.measure.patch3d import learn as learn_scene
from robustbench_sfm.measure.uap import learn as learn_uap
from robustbench_sfm.suites import patch_perturbation, scene_patch_perturbation, uap_perturbation


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default="monodepth2,tt_deit")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    uap.TRAIN_EVAL_IMAGES = 0  # time the learning steps alone, not the learning split's scoring after them
    print(f"torch threads {torch.get_num_threads()}, batch {args.batch}, {args.steps} steps")
    print(f"{'model':12s} {'patch s/step':>13s} {'3d s/step':>10s} {'uap s/step':>11s} {'patch s/view':>13s} "
          f"{'3d s/view':>10s}")
    for name in args.models.split(","):
        ctx = plan_run(name, "clean", "synthetic", progress=False, results="/tmp/bench_patch_results").context
        model, proto = ctx.adapter, ctx.proto
        learn_set, n = open_split("synthetic", "val", size=model.input_size)
        row, learned = [], {}
        for make, learn in ((lambda: patch_perturbation("patch_far", "fixed", 2.0, "fast"), learn_patch),
                            (lambda: scene_patch_perturbation("car", "far", 11.11, "fast"), learn_scene),
                            (lambda: uap_perturbation("uap", 4.0, "fast"), learn_uap)):
            p = make()
            p.params.update(iterations=args.steps, batch=args.batch)
            t0 = time.perf_counter()
            learned[p.name], _ = learn(model, learn_set, n, p, seed=0, device="cpu", protocol=proto)
            row.append((time.perf_counter() - t0) / args.steps)
        batch = load_batch(ctx.dataset, list(range(args.batch)), model.input_size)[0]
        for p, locator in ((patch_perturbation("patch_far", "fixed", 2.0, "fast"), "patch"),
                           (scene_patch_perturbation("car", "far", 11.11, "fast"), "scene_patch")):
            p = type(p)(p.kind, p.name, p.level, p.params, {locator: learned[p.name]})
            t0 = time.perf_counter()
            if locator == "patch":
                patch_images(model, batch, p, "cpu", proto, 0, PatchTally(1.0), {})
            else:
                scene_images(model, batch, p, "cpu", proto, 0, PatchTally(1.0, SCENE_METRICS), {},
                             scenes_of(ctx.dataset))
            row.append((time.perf_counter() - t0) / len(batch.samples))
        print(f"{name:12s} {row[0]:13.3f} {row[1]:10.3f} {row[2]:11.3f} {row[3]:13.3f} {row[4]:10.3f}")


if __name__ == "__main__":
    main()
