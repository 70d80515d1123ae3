"""Running jobs: measure their cards and write each (with its preview) atomically.

`run_jobs` is what every executor calls, in-process (with the plan's context),
in a worker process or as a Ray task (each opens its own: context.open_context),
with the jobs of one *pass* (executors.passes: cards of one run that share one
walk over the data). It is idempotent: a job whose card already exists (a retry after the worker died
just after writing it) returns that card unchanged, and a card is only ever
written whole (temporary file, then rename), so a killed pass leaves the
cards it wrote complete and the others absent.
"""
from __future__ import annotations

import hashlib
import os
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

import corruptions

from ..cards import CardError, make_card
from ..errors import InputError
from ..files import atomic_path
from ..measure import efficiency
from ..measure.energy import energy_meter
from ..measure.learned import Learned, learned_of
from ..measure.learning import learned_path, load_learned, save_learned, tensor_sha256
from ..measure.measurement import Measurement
from ..measure.passes import measure_pass
from ..results import card_path, read_card, write_card
from ..suites import Perturbation
from ..vocabulary import Kind
from .context import Context, open_context
from .journal import Journal
from .plan import Job


def write_preview(card_file, arrays: dict) -> str:
    """`<card>.preview.npz` beside the card (atomic); returns its name. Deflate
    at level 1: a fifth of numpy's default cost (which was 11 ms of a 96x320
    card's fixed cost), nearly the same size for images and disparities."""
    import zipfile

    target = card_file.with_name(card_file.name[: -len(".json")] + ".preview.npz")
    with atomic_path(target) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED,
                                                     compresslevel=1) as z:
        for name, arr in arrays.items():
            with z.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(arr), allow_pickle=False)
    return target.name


def _card(ctx: Context, job: Job, out: Measurement, energy: dict) -> dict:
    """The card of ``job`` from its measurement (not yet written)."""
    run = ctx.setup.run
    p = job.perturbation
    pert = p.as_card()
    if out.attack is not None:  # what the attack ran; the worst-case / universal / patch records stay in card["attack"]
        pert["params"] = {**pert["params"], **{k: v for k, v in out.attack.items()
                                               if k not in ("worst_case", "universal", "patch")}}
    n = len(ctx.indices)
    timings = {"seconds": out.seconds, "ms_per_image": 1000 * out.seconds / max(n, 1),
               "device": str(run.device), "threads": torch.get_num_threads()}
    if out.stages:
        timings["stages"] = out.stages
    if out.shared_pass is not None:
        timings["pass"] = out.shared_pass
    card = make_card(
        model=ctx.model_card, dataset=dict(ctx.ident),
        perturbation=pert, protocol=ctx.protocol_card(job.suite), seed=run.seed, metrics=out.metrics,
        n_images=out.n_images, suite={"name": job.suite[0], "version": job.suite[1]},
        timings=timings, energy={**energy, "n_frames": n}, extra=out.card_parts(),
    )
    card["perturbation"]["corruptions_params_hash"] = corruptions.params_hash() if p.kind == Kind.CORRUPTION else None
    if out.preview:  # written first: a card never names a missing preview
        card["preview"] = write_preview(card_path(run.results, card), out.preview)
    return card


def measure_cards(ctx: Context, jobs: list[Job], progress: bool = False) -> list[dict]:
    """The cards of ``jobs`` (all of ``ctx``'s run; not yet written): an
    efficiency card on its own, every other card in one pass over the data.
    The energy of a pass is shared equally by its cards."""
    run, adapter = ctx.setup.run, ctx.adapter
    cards: dict[int, dict] = {}
    data_jobs = []
    for i, job in enumerate(jobs):
        p = job.perturbation
        if p.kind != Kind.EFFICIENCY:
            data_jobs.append((i, job))
            continue
        meter = energy_meter(run.device)
        meter.start()
        t0 = time.perf_counter()
        metrics, details = efficiency.measure(adapter, run.device, batch=p.params["throughput_batch"],
                                              min_seconds=p.params["min_seconds"])
        out = Measurement(metrics, 0, time.perf_counter() - t0, efficiency=details)
        cards[i] = _card(ctx, job, out, meter.stop())
    if data_jobs:
        perts = [job.perturbation for _, job in data_jobs]
        learned = {}  # position in the pass -> (its kind, the learned tensor, its record, its file)
        for k, (_, job) in enumerate(data_jobs):
            entry = learned_of(job.perturbation)
            if entry is not None:
                learned[k] = (entry, *learned_tensor(ctx, job, entry, progress))
                p = job.perturbation
                perts[k] = Perturbation(p.kind, p.name, p.level, p.params,
                                        {**p.locators, entry.locator: entry.carried(learned[k][1])})
        quiet = not progress or not sys.stderr.isatty()  # bars only on a terminal
        desc = perts[0].label if len(perts) == 1 else f"{len(perts)} cards"
        meter = energy_meter(run.device)
        meter.start()
        # nothing lost on Ctrl-C or a kill: the pass journals after each chunk and resumes from its last one
        journal = pass_journal(ctx, [job for _, job in data_jobs])
        resume = journal.load() if ctx.verified else None
        if resume is not None and progress:
            print(f"rbsfm: resuming {desc} after {resume[0]} finished chunk(s) ({journal.path})", file=sys.stderr)
        with tqdm(total=len(ctx.indices) * len(perts), desc=desc, unit="img", leave=False, disable=quiet) as bar:
            outs = measure_pass(adapter, ctx.dataset, ctx.indices, perts, protocol=ctx.proto,
                                batch_size=run.batch_size, seed=run.seed, device=run.device,
                                workers=run.workers, loss_config=ctx.loss_config, trajectory=ctx.trajectory,
                                bar=bar, resume=resume, on_chunk=journal.save if ctx.verified else None,
                                reference=ctx.reference)
        energy = meter.stop()
        if energy.get("joules") is not None:
            energy = {**energy, "joules": energy["joules"] / len(perts), "shared_by_cards": len(perts)}
        for k, ((i, job), out) in enumerate(zip(data_jobs, outs, strict=True)):
            if k in learned:
                entry, tensor, record, path = learned[k]
                card_file = card_path(run.results, ctx.stub(job.suite, job.perturbation))
                out.attack[entry.locator] = {**record, **out.attack.get(entry.locator, {}),
                                             **learned_files(entry, tensor, path, card_file)}
            cards[i] = _card(ctx, job, out, energy)
    return [cards[i] for i in range(len(jobs))]


def learned_tensor(ctx: Context, job: Job, entry: Learned, progress: bool = False):
    """(tensor, learning record, its file) of a learned perturbation's job (measure/learned.py): read from beside
    its card when an earlier run (or a killed one) learned it for this card's key, else learned now and written
    there."""
    from pathlib import Path

    from ..data.spec import open_split

    run, p = ctx.setup.run, job.perturbation
    if "learned_file" in p.locators:  # transferred: another model's, found by its card's key (harness/plan.py)
        path = Path(p.locators["learned_file"])
        found = load_learned(path, p.params["transfer_from"]["card"])
        if found is None:
            raise InputError(f"{p.label}: {path}, what {p.params['transfer_from']['model']} learned, is missing, "
                             "damaged or another card's: run that model's suite again")
        return (*found, path)
    path = learned_path(card_path(run.results, ctx.stub(job.suite, p)), entry.kind)
    found = load_learned(path, job.key)
    if found is not None:
        return (*found, path)
    split = p.params["learned_on"].partition("@")[0]
    dataset, n = open_split(run.data, split, size=ctx.adapter.input_size, split_file=run.split_file, fit=run.fit)
    if progress:
        print(f"rbsfm: learning {p.label} of {run.model} on {run.data} split {split!r} ({n} images, "
              f"{p.params['iterations']} iterations x batch {p.params['batch']})", file=sys.stderr)
    # the model under test, or (a transfer from an ensemble of others: harness/plan.py) those models together
    learner = p.locators.get("learner", ctx.adapter)
    tensor, record = entry.learn(learner, dataset, n, p, seed=run.seed, device=run.device, protocol=ctx.proto)
    save_learned(path, job.key, tensor, record)
    return tensor, record, path


def learned_files(entry: Learned, tensor, path, card_file) -> dict:
    """What the card says of the learned files: the universal delta (its npz), or the patch texture as the 8-bit
    PNG the pass evaluated (written here, beside the card) and its npz; paths relative to the card's folder."""
    from ..files import write_atomic
    from ..measure.patch import png_bytes

    learned = os.path.relpath(path, card_file.parent)  # beside it, or (transferred) beside the source's card
    if entry.kind == "uap":
        return {"delta": {"file": learned, "sha256": tensor_sha256(tensor), "shape": list(tensor.shape)}}
    png = png_bytes(tensor)
    target = card_file.with_name(card_file.name[: -len(".json")] + ".patch.png")
    write_atomic(target, png)
    return {"texture": {"file": target.name, "sha256": hashlib.sha256(png).hexdigest(), "side": int(tensor.shape[-1]),
                        "learned": learned}}


def pass_journal(ctx: Context, jobs: list[Job]) -> Journal:
    """The journal of the pass that measures these jobs' data cards (all but the efficiency card)."""
    run = ctx.setup.run
    keys = [job.key for job in jobs if job.perturbation.kind != Kind.EFFICIENCY]
    return Journal(run.results, keys, run.batch_size, len(ctx.indices))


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


def finished_card(job: Job, stub: dict) -> dict | None:
    """The job's card if a complete one is already on disk (a damaged one counts as missing)."""
    path = card_path(job.setup.run.results, stub)
    if not path.exists():
        return None
    try:
        card = read_card(path)
    except CardError:
        return None
    return card if card.get("key") == job.key else None


def run_jobs(jobs: list[Job], context: Context | None = None, progress: bool = False) -> list[dict]:
    """Measure the cards of ``jobs`` (jobs of one run: the same setup) in one
    pass and write each; returns, per job, {key, path, line, flags, skipped,
    pid, card} (plain data, for any executor). A job whose card is already on
    disk is skipped (its card returned as it is). ``context``: the one the plan
    opened (the in-process executor's); a worker process opens its own."""
    setup = jobs[0].setup
    if any(j.setup != setup for j in jobs):
        raise ValueError("run_jobs: the jobs of one pass must share their setup")
    if setup.execution.threads:
        torch.set_num_threads(int(setup.execution.threads))
    ctx = context if context is not None else open_context(setup, progress)
    results_dir = setup.run.results
    results: dict[int, dict] = {}
    todo = []
    for i, job in enumerate(jobs):
        stub = ctx.stub(job.suite, job.perturbation)
        if stub["key"] != job.key:  # e.g. a node whose checkpoint file or data differ from the planner's
            raise InputError(f"job {job.label} of {setup.run.model}: this worker computes card key {stub['key']}, "
                             f"the plan said {job.key}; the checkpoint ({ctx.model_card['checkpoint']}) or the data "
                             f"({setup.run.data}) differ between the planning machine and this one")
        done = finished_card(job, stub) if ctx.verified else None  # an unverified model is always measured
        if done is not None:
            results[i] = {"key": job.key, "path": str(card_path(results_dir, done)), "line": None,
                          "flags": done.get("flags", []), "skipped": True, "pid": os.getpid(), "card": done}
        else:
            todo.append((i, job))
    if todo:
        for (i, job), card in zip(todo, measure_cards(ctx, [j for _, j in todo], progress), strict=True):
            path = write_card(card, results_dir)
            results[i] = {"key": job.key, "path": str(path), "line": summary_line(job, card),
                          "flags": card.get("flags", []), "skipped": False, "pid": os.getpid(), "card": card}
        pass_journal(ctx, [j for _, j in todo]).remove()  # every card of the pass is written: nothing to resume
    return [results[i] for i in range(len(jobs))]
