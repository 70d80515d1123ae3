"""`benchmark()`: plan the cards of a run, skip what exists, execute the rest.

The flow, one file per step:
  plan.py      (model, suite, data, options) -> Jobs, one per card, and which exist
  executors.py where the jobs run: local, --jobs N processes, or Ray tasks
  job.py       one job: measure (measure.py) and write its card atomically
  runner.py    this file: the above for one run or a sweep, then the checks
               across a suite's cards (attack RMSE monotone in eps) and the
               DataFrame of the cards

Cards are skipped when they exist, so a killed run resumes; the same cards
come out whichever executor ran them.
"""
from __future__ import annotations

import sys
from typing import Optional

import pandas as pd
from tqdm import tqdm

from .attack_checks import failed_checks, monotone_check
from .executors import execute, validate_executor
from .plan import HARNESS_VERSION, Plan, plan_run
from .results import ResultsStore, flatten_card
from .suites import Suite

# the measuring pieces, importable from here as before the split
from .measure import corrupt_images, load_batch, run_perturbation, sample_rng

__all__ = ["benchmark", "run_plans", "add_monotone_checks", "HARNESS_VERSION",
           "corrupt_images", "load_batch", "run_perturbation", "sample_rng"]


def add_monotone_checks(store: ResultsStore, stubs: list[dict]) -> list[dict]:
    """Across the suite's cards: is each attack's RMSE monotone in eps (clean
    as eps 0)? Recorded on every attack card of that attack (rewritten
    atomically); returns the suite's cards."""
    cards = [c for c in map(store.lookup, stubs) if c is not None]
    clean = [c for c in cards if c["perturbation"]["kind"] == "clean"]
    clean_rmse = clean[0]["metrics"].get("rmse") if clean else None
    by_attack: dict[str, list[dict]] = {}
    for c in cards:
        if c["perturbation"]["kind"] == "attack":
            by_attack.setdefault(c["perturbation"]["name"], []).append(c)
    for group in by_attack.values():
        points = [(c["perturbation"]["level"], c["metrics"].get("rmse")) for c in group]
        if clean_rmse is not None:
            points.append((0.0, clean_rmse))
        check = monotone_check(points)
        if len(check["eps"]) < 3:  # fewer than two attacked levels (or no GT): nothing to say
            continue
        for c in group:
            if c.get("checks", {}).get("monotone_in_eps") != check:
                c.setdefault("checks", {})["monotone_in_eps"] = check
                c["flags"] = failed_checks(c["checks"])
                store.write(c)
    return cards


def _say(line: str) -> None:
    tqdm.write(line, file=sys.stderr)  # above the bars, not through them
    sys.stderr.flush()


def warn_flags(cards: list[dict]) -> None:
    for c in cards:
        if c.get("flags"):
            print(f"rbsfm: warning: {c['perturbation']['name']}@{c['perturbation']['level']:g} "
                  f"failed {', '.join(c['flags'])}", file=sys.stderr, flush=True)


def run_plans(plans: list[Plan], *, executor: str = "local", jobs: int = 1, progress: bool = True,
              **executor_options) -> list[pd.DataFrame]:
    """Execute the jobs the plans still need (all plans' jobs at once, so
    they spread over the workers), then check each run's suite across its
    cards; one DataFrame of cards per plan."""
    work, queued = [], set()
    for plan in plans:
        for job in plan.jobs:
            if job.key in plan.done:
                if progress:
                    _say(f"rbsfm: [{job.index}/{job.of}] {job.label}: card exists, skipped")
            elif job.key not in queued:  # two suites of a sweep may share a card (their clean one)
                queued.add(job.key)
                work.append((job, plan.model))
    quiet = not progress or not sys.stderr.isatty()  # bars only on a terminal
    name = plans[0].jobs[0].setup.model if len(plans) == 1 and plans[0].jobs else "sweep"
    with tqdm(total=len(work), desc=name, unit="card", disable=quiet) as bar:
        def on_result(job, result):
            bar.update(1)
            if progress and result.get("line"):
                _say(result["line"])

        execute(work, executor, jobs=jobs, on_result=on_result, progress=progress, **executor_options)
    frames = []
    for plan in plans:
        store = plan.store or ResultsStore(plan.jobs[0].setup.results) if plan.jobs else None
        if store is not None:
            store.drop_replaced_damaged()  # a damaged copy under another name, now measured again
        cards = add_monotone_checks(store, plan.stubs) if store is not None else []
        warn_flags(cards)
        frames.append(pd.DataFrame([flatten_card(c) for c in cards]))
    return frames


def benchmark(model, suite: str | Suite = "clean", data: str = "synthetic", *, split: Optional[str] = None,
              split_file: Optional[str] = None, checkpoint: Optional[str] = None, limit: Optional[int] = None,
              results: str = "results", device: str = "cpu", batch_size: int = 4, seed: int = 0, workers: int = 1,
              protocol: Optional[str] = None, progress: bool = True, random_weights: bool = False,
              alignment: Optional[str] = None, executor: str = "local", jobs: int = 1,
              threads: Optional[int] = None, address: Optional[str] = None, gpus_per_job: float = 0.0,
              cpus_per_job: float = 1.0, max_retries: int = 3):
    """Run ``suite`` on ``model`` (a name, an adapter, or any object with
    ``depth``) over ``data``; returns a DataFrame of the suite's cards.

    checkpoint: a path, or 'demo' for a bundled model's demo checkpoint (the
    default on synthetic). A bundled model on other data without one is an
    InputError unless ``random_weights`` asks for random initialisation.

    Pose: on a split of consecutive frames with GT poses (synthetic `odom`,
    `kitti-odom`), a model with `pose` also gets trajectory errors on every
    card (trajectory.py), aligned by ``alignment`` ('scale' by default or
    '7dof'); naming ``alignment`` on a split without trajectories is an error.

    Where it runs: ``executor`` 'local' (``jobs`` > 1: that many worker
    processes) or 'ray' (``address``, ``gpus_per_job``, ``cpus_per_job``,
    ``max_retries``); ``threads``: torch threads per job."""
    validate_executor(executor, jobs, address, gpus_per_job, cpus_per_job)
    plan = plan_run(model, suite, data, split=split, split_file=split_file, checkpoint=checkpoint, limit=limit,
                    results=results, device=device, batch_size=batch_size, seed=seed, workers=workers,
                    protocol=protocol, progress=progress, random_weights=random_weights, alignment=alignment,
                    threads=threads, plan_device=device if executor == "local" and jobs == 1 else "cpu")
    return run_plans([plan], executor=executor, jobs=jobs, progress=progress, address=address,
                     gpus_per_job=gpus_per_job, cpus_per_job=cpus_per_job, max_retries=max_retries)[0]
