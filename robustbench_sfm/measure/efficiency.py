"""The `efficiency` suite: what a model costs per frame (docs/PROTOCOLS.md §10).

For the depth network and the pose (+ intrinsics) network separately:
parameters, MACs per frame (torch.utils.flop_counter.FlopCounterMode:
MACs = FLOPs / 2 of one batch-1 forward), frames per second at batch 1
(latency) and at a throughput batch, timed with torch.utils.benchmark
(warm-up, device synchronisation, median and IQR over blocks, the thread
count set and recorded), peak memory, and J/frame through the energy meters
(energy.py) with its source, or null with the reason.

fps is the pure network forward on inputs already on the device: no data
loading, no host-device copies. Numbers depend on the machine: compare only
rows measured on the same device in the same run.
"""
from __future__ import annotations

import resource
import sys
from collections.abc import Callable

import torch

from ..adapter import ModelAdapter
from .attack_losses import call_pose
from .energy import energy_meter

THROUGHPUT_BATCH = 8


def _params(model: ModelAdapter) -> dict[str, int | None]:
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    if hasattr(model, "depth_net") and hasattr(model, "pose_net"):
        return {"depth": count(model.depth_net), "pose": count(model.pose_net)}
    return {"depth": sum(count(m) for m in model.modules()), "pose": None}  # the adapter's modules, not split


def _macs(fn: Callable[[], object]) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops() // 2)


def _time(fn: Callable[[], object], batch: int, min_seconds: float, warmup: int) -> dict:
    from torch.utils.benchmark import Timer

    with torch.no_grad():
        for _ in range(warmup):
            fn()
        m = Timer(stmt="fn()", globals={"fn": fn}, num_threads=torch.get_num_threads()).blocked_autorange(
            min_run_time=min_seconds)
    times = sorted(m.times)
    q = lambda f: times[min(len(times) - 1, int(f * (len(times) - 1) + 0.5))]  # noqa: E731
    return {"fps": batch / m.median, "fps_iqr": batch / q(0.25) - batch / q(0.75),
            "ms_per_batch": 1000 * m.median, "blocks": len(times), "batch": batch}


def _energy(fn: Callable[[], object], batch: int, device: str, frames: int) -> dict:
    meter = energy_meter(device)
    meter.start()
    with torch.no_grad():
        for _ in range(max(1, frames // batch)):
            fn()
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    e = meter.stop()
    n = max(1, frames // batch) * batch
    j = e.get("joules")
    return {"j_per_frame": None if j is None else j / n, "source": e.get("source"), "reason": e.get("reason"),
            "frames": n}


def measure(model: ModelAdapter, device: str = "cpu", *, min_seconds: float = 1.0, warmup: int = 3,
            batch: int = THROUGHPUT_BATCH, energy_frames: int = 64) -> tuple[dict, dict]:
    """(metrics, details) of the efficiency card."""
    h, w = model.input_size
    gen = torch.Generator().manual_seed(0)
    x = {b: torch.rand(b, 3, h, w, generator=gen).to(device) for b in (1, batch)}
    y = {b: torch.rand(b, 3, h, w, generator=gen).to(device) for b in (1, batch)}
    nets = {"depth": lambda b: (lambda: model.depth(x[b]))}
    if "pose" in model.capabilities:  # pose (and K, which the same forward gives for learned-K models)
        nets["pose"] = lambda b: (lambda: call_pose(model, x[b], y[b], 1))
    params = _params(model)
    metrics: dict = {}
    details: dict = {"threads": torch.get_num_threads(), "device": str(device), "input_size": [h, w],
                     "throughput_batch": batch, "torch": torch.__version__}
    if device.startswith("cuda"):
        details["gpu"] = torch.cuda.get_device_name(torch.device(device))
        torch.cuda.reset_peak_memory_stats(torch.device(device))
    for name, make in nets.items():
        metrics[f"params_{name}"] = params.get(name)
        metrics[f"macs_{name}"] = _macs(make(1))
        for b in (1, batch):
            t = _time(make(b), b, min_seconds, warmup)
            metrics[f"fps_{name}_b{b}"] = t["fps"]
            details[f"{name}_b{b}"] = t
        e = _energy(make(batch), batch, device, energy_frames)
        metrics[f"j_per_frame_{name}"] = e["j_per_frame"]
        details[f"{name}_energy"] = e
    if device.startswith("cuda"):
        metrics["peak_memory_mb"] = torch.cuda.max_memory_allocated(torch.device(device)) / 2**20
        details["peak_memory"] = "torch.cuda.max_memory_allocated over the measurement"
    else:
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        metrics["peak_memory_mb"] = rss / (2**20 if sys.platform == "darwin" else 2**10)
        details["peak_memory"] = "peak RSS of the whole process (CPU: no per-network counter)"
    return metrics, details
