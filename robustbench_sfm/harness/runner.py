"""`benchmark()`: plan the cards of a run, skip what exists, execute the rest.

The flow, one file per step:
  plan.py      (model, suite, data, options) -> Jobs, one per card, and which exist
  executors.py where the jobs run: local, --jobs N processes, or Ray tasks
  job.py       one job: measure (the measure/ package) and write its card atomically
  runner.py    this file: the above for one run or a sweep; the cards each run
               measured (or found), and their DataFrame (reporting builds its
               interval columns and judges the attacks' monotonicity in eps)

Cards are skipped when they exist, so a killed run resumes; the same cards
come out whichever executor ran them.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import pandas as pd
from tqdm import tqdm

from ..options import ExecutionOptions, RunOptions, from_kwargs, options_signature
from ..suites import Suite
from ..vocabulary import Executor
from .executors import execute
from .plan import HARNESS_VERSION, Plan, plan

__all__ = ["benchmark", "run_benchmark", "run_plans", "RunResult", "HARNESS_VERSION"]


@dataclass
class RunResult:
    """One run's outcome: its suite's cards, in suite order (measured now or found), as written,
    and their rows (reporting.evidence.cards_frame: with 95 % intervals and the attacks' monotonicity
    in eps judged across these cards)."""

    cards: list[dict]
    frame: pd.DataFrame


class CardBar(tqdm):
    """The cards' progress bar, its rate (and so its ETA) counted from the
    first finished card on: the first one also pays the run's one-off
    set-up (rendering or opening the split, warming up the model), and an
    average that includes it promised minutes for a run that ended a second
    later. Until a second card is done the ETA is '?'."""

    _first: tuple[float, float] | None = None  # (cards, time) when the first card finished

    def update(self, n: float = 1):
        out = super().update(n)
        if self._first is None and not self.disable:  # (a disabled bar keeps no clock)
            self._first = (self.n, self._time())
        return out

    @property
    def format_dict(self):
        d = super().format_dict
        if self._first is not None and not self.disable:
            done, since = self.n - self._first[0], self._time() - self._first[1]
            d["rate"] = done / since if done and since > 0 else 0  # 0: tqdm shows the ETA as '?'
        return d


def _say(line: str) -> None:
    tqdm.write(line, file=sys.stderr)  # above the bars, not through them
    sys.stderr.flush()


def warn_flags(cards: list[dict]) -> None:
    for c in cards:
        if c.get("flags"):
            print(f"rbsfm: warning: {c['perturbation']['name']}@{c['perturbation']['level']:g} "
                  f"failed {', '.join(c['flags'])}", file=sys.stderr, flush=True)


def run_plans(plans: list[Plan], execution: ExecutionOptions | None = None, *,
              progress: bool = True) -> list[RunResult]:
    """Execute the jobs the plans still need (all plans' jobs at once, so
    they spread over the workers); one RunResult per plan. The in-process
    executor measures with each plan's own context."""
    from ..reporting.evidence import cards_frame
    from ..reporting.monotone import with_monotone_checks

    execution = execution or ExecutionOptions()
    work, queued = [], set()
    for planned in plans:
        for job in planned.jobs:
            if job.key in planned.done:
                if progress:
                    _say(f"rbsfm: [{job.index}/{job.of}] {job.label}: card exists, skipped")
            elif job.key not in queued:  # two suites of a sweep may share a card (their clean one)
                queued.add(job.key)
                work.append((job, planned))
    quiet = not progress or not sys.stderr.isatty()  # bars only on a terminal
    name = plans[0].jobs[0].setup.run.model if len(plans) == 1 and plans[0].jobs else "sweep"
    measured: dict[str, dict] = {}
    with CardBar(total=len(work), desc=name, unit="card", disable=quiet) as bar:
        def on_result(_job, result):
            measured[result["key"]] = result["card"]
            bar.update(1)
            if progress and result.get("line"):
                _say(result["line"])

        execute(work, execution, on_result=on_result, progress=progress)
    out = []
    for planned in plans:
        store = planned.store
        if store is not None:
            store.drop_replaced_damaged()  # a damaged copy under another name, now measured again
        found = [measured.get(s["key"]) or (store.lookup(s) if store is not None else None) for s in planned.stubs]
        cards = with_monotone_checks([c for c in found if c is not None])
        warn_flags(cards)
        out.append(RunResult(cards, cards_frame(cards)))
    return out


@options_signature
def benchmark(model, suite: str | Suite = "clean", data: str = "synthetic", *, progress: bool = True, **options):
    """Run ``suite`` on ``model`` (a name, an adapter, or any object with
    ``depth``) over ``data``; returns a DataFrame of the suite's cards.

    ``options``: any field of `RunOptions` (what the run is: checkpoint,
    split, limit, seed, severities, eps, protocol, alignment, batch_size,
    workers, device, results, ...) or `ExecutionOptions` (where it runs:
    executor, jobs, threads, address, gpus_per_job, cpus_per_job,
    max_retries); robustbench_sfm/options.py documents each.

    checkpoint: a path, or 'demo' for a bundled model's demo checkpoint (the
    default on synthetic); weights: a release name instead (`rbsfm weights`),
    fetched and verified once. A bundled model on other data without either
    is an InputError unless ``random_weights`` asks for random initialisation.

    Pose: on a split of consecutive frames with GT poses (synthetic `odom`,
    `kitti-odom`), a model with `pose` also gets trajectory errors on every
    card (measure/trajectory.py), aligned by ``alignment`` ('scale' by default
    or '7dof'); naming ``alignment`` on a split without trajectories is an error.

    Where it runs: ``executor`` 'local' (``jobs`` > 1: that many worker
    processes) or 'ray'; a Ray or multi-process run needs a model *name*."""
    run, execution, _ = from_kwargs(model, suite, data, options)
    return run_benchmark(run, execution, progress=progress)


def run_benchmark(run: RunOptions, execution: ExecutionOptions | None = None, *, progress: bool = True
                  ) -> pd.DataFrame:
    """`benchmark` on option objects (the CLI's door: its flags are already a
    RunOptions and an ExecutionOptions): plan the run, execute what is missing."""
    execution = execution or ExecutionOptions()
    local = execution.executor == Executor.LOCAL and execution.jobs == 1
    p = plan(run, execution, progress=progress, plan_device=run.device if local else "cpu")
    return run_plans([p], execution, progress=progress)[0].frame
