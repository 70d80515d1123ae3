"""Running one job: measure one card and write it (with its preview) atomically.

`run_job` is what every executor calls, in-process, in a worker process or
as a Ray task. It is idempotent: a job whose card already exists (a retry
after the worker died just after writing it) returns that card unchanged, and
a card is only ever written whole (temporary file, then rename), so a killed
job leaves either no card or a complete one.
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any, Optional

import numpy as np
import torch
from tqdm import tqdm

import corruptions

from . import efficiency
from .energy import energy_meter
from .errors import InputError
from .measure import run_perturbation
from .plan import Context, Job, prepare
from .results import CardError, card_path, make_card, read_card, write_card


def write_preview(card_file, arrays: dict) -> str:
    """`<card>.preview.npz` beside the card (compressed, atomic); returns its name."""
    card_file.parent.mkdir(parents=True, exist_ok=True)
    target = card_file.with_name(card_file.name[: -len(".json")] + ".preview.npz")
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, target)
    return target.name


def measure_card(ctx: Context, job: Job, progress: bool = False) -> dict:
    """The card of ``job`` (not yet written)."""
    p = job.as_perturbation()
    setup, adapter = ctx.setup, ctx.adapter
    meter = energy_meter(setup.device)
    meter.start()
    if p.kind == "efficiency":
        t0 = time.perf_counter()
        metrics, details = efficiency.measure(adapter, setup.device, batch=p.params["throughput_batch"],
                                              min_seconds=p.params["min_seconds"])
        out = {"metrics": metrics, "n_images": 0, "seconds": time.perf_counter() - t0, "efficiency": details}
    else:
        quiet = not progress or not sys.stderr.isatty()  # bars only on a terminal
        with tqdm(total=len(ctx.indices), desc=p.label, unit="img", leave=False, disable=quiet) as bar:
            out = run_perturbation(adapter, ctx.dataset, ctx.indices, p, protocol=ctx.proto,
                                   batch_size=setup.batch_size, seed=setup.seed, device=setup.device,
                                   workers=setup.workers, loss_config=ctx.loss_config,
                                   trajectory=ctx.trajectory, bar=bar)
    energy = meter.stop()
    extra = {k: out[k] for k in ("attack", "checks", "flags", "pose", "efficiency") if k in out}
    pert = p.as_card()
    if "attack" in out:
        pert["params"] = {**pert["params"], **out["attack"]}
    n = len(ctx.indices)
    card = make_card(
        model=ctx.model_card, dataset={**ctx.ident, "name": ctx.ident["key"], "kind": ctx.ident["name"]},
        perturbation=pert, protocol=ctx.protocol_card(job.suite), seed=setup.seed, metrics=out["metrics"],
        n_images=out["n_images"], suite={"name": job.suite[0], "version": job.suite[1]},
        timings={"seconds": out["seconds"], "ms_per_image": 1000 * out["seconds"] / max(n, 1),
                 "device": str(setup.device), "threads": torch.get_num_threads()},
        energy={**energy, "n_frames": n}, extra=extra,
    )
    card["perturbation"]["corruptions_params_hash"] = corruptions.params_hash() if p.kind == "corruption" else None
    if out.get("preview"):  # written first: a card never names a missing preview
        card["preview"] = write_preview(card_path(setup.results, card), out["preview"])
    return card


def summary_line(job: Job, card: dict) -> str:
    """The progress line of a finished card."""
    m = {k: float("nan") if v is None else v for k, v in card["metrics"].items()}  # a card stores NaN as null
    parts = [f"abs_rel {m['abs_rel']:.4f} rmse {m['rmse']:.3f}"] if "abs_rel" in m else []
    if "fps_depth_b1" in m:
        parts.append(f"depth {m['fps_depth_b1']:.1f} fps (batch 1), {m['macs_depth'] / 1e9:.2f} GMACs")
    if "t_err" in m:
        parts.append(f"t_err {m['t_err']:.2f}% r_err {m['r_err']:.2f}°/100m ate {m['ate']:.4f}")
    return (f"rbsfm: [{job.index}/{job.of}] {job.label}: {', '.join(parts) or 'no GT'} "
            f"({card['timings']['seconds']:.1f} s)")


def finished_card(job: Job, stub: dict) -> Optional[dict]:
    """The job's card if a complete one is already on disk (a damaged one counts as missing)."""
    path = card_path(job.setup.results, stub)
    if not path.exists():
        return None
    try:
        card = read_card(path)
    except CardError:
        return None
    return card if card.get("key") == job.key else None


def run_job(job: Job, model: Any = None, progress: bool = False) -> dict:
    """Measure ``job``'s card and write it; returns {key, path, line, flags,
    skipped, pid} (plain data, for any executor). ``model``: the adapter
    object of a run given one."""
    if job.setup.threads:
        torch.set_num_threads(int(job.setup.threads))
    ctx = prepare(job.setup, model, progress)
    stub = ctx.stub(job.suite, job.as_perturbation())
    if stub["key"] != job.key:  # e.g. a node whose checkpoint file or data differ from the planner's
        raise InputError(f"job {job.label} of {job.setup.model}: this worker computes card key {stub['key']}, "
                         f"the plan said {job.key}; the checkpoint ({ctx.model_card['checkpoint']}) or the data "
                         f"({job.setup.data}) differ between the planning machine and this one")
    done = finished_card(job, stub)
    if done is not None:
        return {"key": job.key, "path": str(card_path(job.setup.results, done)), "line": None,
                "flags": done.get("flags", []), "skipped": True, "pid": os.getpid()}
    card = measure_card(ctx, job, progress)
    path = write_card(card, job.setup.results)
    return {"key": job.key, "path": str(path), "line": summary_line(job, card), "flags": card.get("flags", []),
            "skipped": False, "pid": os.getpid()}
