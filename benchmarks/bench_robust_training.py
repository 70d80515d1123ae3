"""What robust training costs per step: the demo monodepth2's training step
(forward, backward, optimiser) with plain training, noise / blur
augmentation, AugMix and adversarial training (PGD 1 and 2 steps at eps 4),
side by side in one run, on the same batches of the embedded default.

    python benchmarks/bench_robust_training.py [--steps 12] [--batch-size 4] [--threads N]

Prints seconds per step (median over the steps after a warm-up one) and the
ratio to plain training.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from robustbench_sfm.data.sample import collate_samples
from robustbench_sfm.models.zoo import zoo_config
from robustbench_sfm.training.recipes import AdversarialTraining, corruption_augment, recipe_for
from robustbench_sfm.training.trainer import _optimizer, build_model, train_step, training_data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    config = zoo_config("monodepth2", "demo")
    base = recipe_for(config, "demo").with_(batch_size=a.batch_size)
    recipes = {
        "plain": base,
        "noise augmentation": base.with_(augment=corruption_augment("noise")),
        "blur augmentation": base.with_(augment=corruption_augment("blur")),
        "AugMix (all 15)": base.with_(augment=corruption_augment("noise,blur,weather,digital", augmix=True)),
        "adversarial, PGD 1 step eps 4": base.with_(adversarial=AdversarialTraining(4.0, steps=1)),
        "adversarial, PGD 2 steps eps 4": base.with_(adversarial=AdversarialTraining(4.0, steps=2)),
    }
    train_set, _ = training_data(config, base)
    batches = [collate_samples([train_set[(s * a.batch_size + i) % len(train_set)] for i in range(a.batch_size)])
               for s in range(a.steps + 1)]
    rows = []
    for label, recipe in recipes.items():
        model = build_model(config, recipe, seed=0)
        opts = [_optimizer(model.depth_net.parameters(), recipe.depth_optim),
                _optimizer(model.pose_net.parameters(), recipe.pose_optim)]
        model.train()
        times = []
        for s, batch in enumerate(batches):
            t0 = time.perf_counter()
            loss, _ = train_step(model, batch, recipe, torch.Generator().manual_seed(s), False)
            for o in opts:
                o.zero_grad(set_to_none=True)
            loss.mean().backward()
            for o in opts:
                o.step()
            if s:  # the first step warms up allocators and kernels
                times.append(time.perf_counter() - t0)
        rows.append((label, statistics.median(times)))
        print(f"{label}: {rows[-1][1]:.3f} s / step", flush=True)
    plain = rows[0][1]
    print(f"\nrobust training cost, demo monodepth2 at 96x320, batch {a.batch_size}, {a.steps} steps each, "
          f"{torch.get_num_threads()} threads")
    print("| recipe | s / step | × plain |")
    print("|---|---|---|")
    for label, s in rows:
        print(f"| {label} | {s:.3f} | {s / plain:.2f} |")


if __name__ == "__main__":
    main()
