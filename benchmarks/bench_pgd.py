"""PGD overhead: `attacks.pgd` vs the same number of plain forward+backward
passes of the same model (gradient w.r.t. the input), measured side by side
(interleaved repeats, medians). Target: overhead <= 10 %.

    python benchmarks/bench_pgd.py [--iterations 20] [--batch 4] [--size 96x320]
"""
from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from attacks import pgd


def conv_net(width: int = 32) -> nn.Module:
    return nn.Sequential(
        nn.Conv2d(3, width, 3, padding=1), nn.ReLU(),
        nn.Conv2d(width, width, 3, stride=2, padding=1), nn.ReLU(),
        nn.Conv2d(width, width, 3, padding=1), nn.ReLU(),
        nn.ConvTranspose2d(width, width, 2, stride=2), nn.ReLU(),
        nn.Conv2d(width, 1, 3, padding=1), nn.Sigmoid(),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--size", default="96x320", help="HxW")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    h, w = map(int, args.size.split("x"))
    torch.manual_seed(0)
    net = conv_net().eval()
    x = torch.rand(args.batch, 3, h, w)
    loss_fn = lambda z: net(z).flatten(1).mean(1)  # noqa: E731

    def plain_input_grad():
        for _ in range(args.iterations):
            z = x.clone().requires_grad_(True)
            (g,) = torch.autograd.grad(loss_fn(z).sum(), z)

    def plain_backward():
        for _ in range(args.iterations):
            net.zero_grad(set_to_none=True)
            z = x.clone().requires_grad_(True)
            loss_fn(z).sum().backward()
        net.zero_grad(set_to_none=True)

    def attack():
        pgd(x, loss_fn, 16.0, iterations=args.iterations, models=[net])

    timings = {"pgd": [], "fwd+bwd (input grad)": [], "fwd+bwd (.backward)": []}
    fns = {"pgd": attack, "fwd+bwd (input grad)": plain_input_grad, "fwd+bwd (.backward)": plain_backward}
    for fn in fns.values():
        fn()  # warm-up
    for _ in range(args.repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            timings[name].append(time.perf_counter() - t)
    med = {k: statistics.median(v) for k, v in timings.items()}
    print(f"PGD overhead: {args.iterations} iterations, batch {args.batch}, {h}x{w}, "
          f"{args.threads} thread(s), torch {torch.__version__}")
    for name, t in med.items():
        print(f"  {name:<22} {1000 * t:9.1f} ms")
    base = med["fwd+bwd (input grad)"]
    print(f"  pgd / plain fwd+bwd (input grad) = {med['pgd'] / base:.3f}  "
          f"(overhead {100 * (med['pgd'] / base - 1):+.1f} %)")
    print(f"  pgd / plain fwd+bwd (.backward)  = {med['pgd'] / med['fwd+bwd (.backward)']:.3f}")


if __name__ == "__main__":
    main()
