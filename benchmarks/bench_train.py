"""Training throughput (optimizer steps/s and samples/s) of the zoo models at
the demo size (96x320, the demo recipe's batch) and at the paper size
(192x640, a few steps; batch --paper-batch, default 2, since the papers'
batch 12 of DeiT-base does not fit a CPU machine's memory comfortably).

    python benchmarks/bench_train.py [--models monodepth2,tt_deit] [--steps 20] [--paper-steps 2]

The first --warmup (--paper-warmup) steps of each measurement (allocator growth, oneDNN
kernel selection per shape) are run but not timed; the figure is the median
step time of the rest.
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch

from robustbench_sfm.data import synthetic as S
from robustbench_sfm.data.sample import collate_samples
from robustbench_sfm.models.sfm import SfMModel
from robustbench_sfm.models.zoo import FAMILIES, zoo_config
from robustbench_sfm.training.recipes import recipe_for
from robustbench_sfm.training.trainer import _optimizer, _pose_param_groups, train_step


def measure(name: str, size: str, steps: int, batch: int, data, warmup: int) -> tuple[float, float]:
    cfg = zoo_config(name, size)
    model = SfMModel(cfg)
    model.train()
    recipe = recipe_for(cfg, "paper" if size == "paper" else "demo")
    optims = [_optimizer(model.depth_net.parameters(), recipe.depth_optim),
              _optimizer(_pose_param_groups(model, recipe), recipe.pose_optim)]
    times = []
    for step in range(warmup + steps):
        batch_s = collate_samples([data[(step * batch + i) % len(data)] for i in range(batch)])
        t = time.perf_counter()
        loss, _ = train_step(model, batch_s, recipe, torch.Generator().manual_seed(step), cfg["learn_intrinsics"])
        for o in optims:
            o.zero_grad(set_to_none=True)
        loss.mean().backward()
        for o in optims:
            o.step()
        if step >= warmup:
            times.append(time.perf_counter() - t)
    med = statistics.median(times)
    return 1 / med, batch / med


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default=",".join(FAMILIES))
    ap.add_argument("--steps", type=int, default=20, help="timed demo-size steps per model")
    ap.add_argument("--paper-steps", type=int, default=2, help="timed paper-size steps per model")
    ap.add_argument("--warmup", type=int, default=3, help="untimed demo-size steps before timing")
    ap.add_argument("--paper-warmup", type=int, default=1, help="untimed paper-size steps before timing")
    ap.add_argument("--paper-batch", type=int, default=2)
    ap.add_argument("--no-paper", action="store_true")
    args = ap.parse_args()
    cfg = S.SyntheticConfig(train_sequences=1, train_frames=30)
    demo_data = S.SyntheticDataset("train", (96, 320), cfg, progress=False)
    paper_data = None if args.no_paper else S.SyntheticDataset("train", (192, 640), cfg, progress=False)
    print(f"training throughput, CPU, {torch.get_num_threads()} threads, torch {torch.__version__}")
    print(f"{'model':<12} {'size':<6} {'batch':>5} {'steps/s':>8} {'samples/s':>10}")
    for name in args.models.split(","):
        demo_batch = recipe_for(zoo_config(name, "demo"), "demo").batch_size
        sps, smp = measure(name, "demo", args.steps, demo_batch, demo_data, args.warmup)
        print(f"{name:<12} {'demo':<6} {demo_batch:>5} {sps:>8.2f} {smp:>10.2f}", flush=True)
        if paper_data is not None:
            sps, smp = measure(name, "paper", args.paper_steps, args.paper_batch, paper_data, args.paper_warmup)
            print(f"{name:<12} {'paper':<6} {args.paper_batch:>5} {sps:>8.3f} {smp:>10.3f}", flush=True)


if __name__ == "__main__":
    main()
