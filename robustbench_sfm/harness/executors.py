"""Where jobs run: `local` (this process, one after another), `processes`
(`--jobs N` worker processes) or `ray` (a Ray cluster, local or remote).

The in-process executor hands each pass the context its plan opened (the
model and data, already loaded); worker processes and Ray tasks open their
own from the jobs' setup (context.open_context). Jobs travel in *passes*
(`passes`): the cheap cards of one run (clean and corruptions: their cost is
mostly loading and corrupting) share one walk over the data, so the samples are loaded and resized once for all of them;
every attack card (its compute dwarfs the loading, and a crash should cost
one card at most) and the efficiency card is a pass of its own. Every
executor calls `job.run_jobs` on a pass and nothing else, so a card is the
same whichever ran it; each card is written atomically into the results
folder, which must therefore be reachable from every worker (one machine, or
a filesystem shared by the cluster's nodes). Results are reported through
``on_result(job, result)`` as they finish, in completion order.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from ..errors import InputError, JobFailedError
from ..options import ExecutionOptions, import_ray
from ..vocabulary import Executor, Kind
from .job import run_jobs
from .plan import Job, Plan

Work = Sequence[tuple[Job, "Plan | None"]]  # (job, the plan it came from: its context and adapter object)
OnResult = Callable[[Job, dict], None]
RAY_CARDS_PER_PASS = 4  # a Ray task measures at most this many cards: a lost node costs little


def shares_a_pass(job: Job) -> bool:
    """Cards whose cost is mostly loading and corrupting share a pass."""
    return job.perturbation.kind in (Kind.CLEAN, Kind.CORRUPTION)


def passes(work: Work, parts: int = 1, max_cards: int | None = None) -> list[list[tuple[Job, Any]]]:
    """The passes of ``work``, in the order of their first job: per run (same
    setup and model), its clean and corruption cards split into ``parts``
    passes (round robin, so expensive corruptions spread out), each of at
    most ``max_cards``; every other card alone."""
    groups: dict = {}
    singles = []
    for job, planned in work:
        if shares_a_pass(job):
            groups.setdefault((job.setup.opens, id(planned)), []).append((job, planned))
        else:
            singles.append([(job, planned)])
    out = []
    for items in groups.values():
        n = max(1, min(parts, len(items)))
        if max_cards:
            n = max(n, -(-len(items) // max_cards))
        out += [items[i::n] for i in range(n)]
    first = {id(job): i for i, (job, _) in enumerate(work)}
    return sorted(out + singles, key=lambda p: first[id(p[0][0])])


def _run_pass(items, progress: bool = False) -> list[dict]:
    planned = items[0][1]
    return run_jobs([job for job, _ in items], planned.context if planned is not None else None, progress)


def _refuse_objects(work: Work, where: str) -> None:
    if any(planned is not None and planned.model is not None for _, planned in work):
        raise InputError(f"{where} needs a registered model name (or package.module:factory): an adapter object "
                         "cannot be sent to worker processes; use the local executor with jobs=1")


def execute(work: Work, execution: ExecutionOptions | None = None, *, on_result: OnResult | None = None,
            progress: bool = True) -> None:
    """Run every job of ``work`` where ``execution`` says ('local' with
    ``jobs`` > 1 means that many worker processes). The options were validated
    when they were made (options.ExecutionOptions)."""
    on_result = on_result or (lambda _job, _result: None)
    ex = execution or ExecutionOptions()
    jobs = ex.jobs
    if ex.executor == Executor.RAY:
        return run_on_ray(work, on_result, address=ex.address, gpus_per_job=ex.gpus_per_job,
                          cpus_per_job=ex.cpus_per_job, max_retries=ex.max_retries)
    if jobs == 1:
        for items in passes(work):
            for (job, _), result in zip(items, _run_pass(items, progress), strict=True):
                on_result(job, result)
        return None
    return run_in_processes(work, on_result, jobs)


# ----------------------------------------------------------------- worker processes
def _init_worker(devices, threads: int) -> None:
    """Runs first in each worker process: one GPU each (before torch touches
    CUDA), and a share of the cores."""
    device = devices.get()
    if device is not None:
        os.environ["CUDA_VISIBLE_DEVICES"] = str(device)
    import torch

    torch.set_num_threads(threads)


def run_in_processes(work: Work, on_result: OnResult, n: int) -> None:
    """N spawned worker processes (spawn, not fork: a forked torch with
    running threads can deadlock). Where several GPUs exist each worker sees
    one of them, round robin."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait

    _refuse_objects(work, "--jobs N")
    ctx = mp.get_context("spawn")
    devices = ctx.Queue()
    gpus = 0
    if any(job.setup.run.device.startswith("cuda") for job, _ in work):
        import torch

        gpus = torch.cuda.device_count()
    for i in range(n):
        devices.put(i % gpus if gpus else None)
    threads = max(1, (os.cpu_count() or 1) // n)
    with ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_init_worker,
                             initargs=(devices, threads)) as pool:
        futures = {pool.submit(run_jobs, [job for job, _ in items]): items for items in passes(work, n)}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_EXCEPTION)
            for f in finished:
                if f.exception() is not None:
                    for other in pending:
                        other.cancel()
                    raise f.exception()
                for (job, _), result in zip(futures[f], f.result(), strict=True):
                    on_result(job, result)


# ----------------------------------------------------------------- Ray
def _cancel(ray, pending) -> None:
    for ref in pending:
        ray.cancel(ref)


def _ray_pass(jobs: list[Job]) -> list[dict]:
    return run_jobs(jobs)


def run_on_ray(work: Work, on_result: OnResult, *, address: str | None, gpus_per_job: float,
               cpus_per_job: float, max_retries: int) -> None:
    """One Ray task per pass (of at most RAY_CARDS_PER_PASS cards) with its
    resource request. ``max_retries``: a task whose worker or node dies is
    run again (a job is idempotent: it finds a card written just before the
    crash). Connects to ``address`` ('auto': the
    running cluster), or to the instance this process already started, or
    starts a local one (and stops it afterwards)."""
    ray = import_ray()
    _refuse_objects(work, "--executor ray")
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=True)
    try:
        task = ray.remote(_ray_pass).options(num_cpus=cpus_per_job, num_gpus=gpus_per_job,
                                             max_retries=max_retries)
        pending = {task.remote([job for job, _ in items]): items
                   for items in passes(work, max_cards=RAY_CARDS_PER_PASS)}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                items = pending.pop(ref)
                job = items[0][0]
                try:
                    results = ray.get(ref)
                except InputError:
                    _cancel(ray, pending)
                    raise
                except ray.exceptions.RayError as exc:
                    _cancel(ray, pending)
                    raise JobFailedError(f"job {job.label} of {job.setup.run.model} failed on Ray after "
                                         f"{max_retries} retries: {type(exc).__name__}: {exc}") from exc
                for (done, _), result in zip(items, results, strict=True):
                    on_result(done, result)
    finally:
        if started:
            ray.shutdown()
