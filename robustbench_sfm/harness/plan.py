"""Planning a run: (model, suite, data, options) -> jobs, one per card.

A `Job` is a plain, picklable description of one card: the run's `RunSetup`
(harness/context.py: the options, the resolved weights, where it executes),
the suite and the perturbation. It holds no tensors and no open files, so it
can cross a process or a Ray node; the worker rebuilds the run's shared
parts from it (context.open_context), once per process, and never trains.

`plan` is the only step that resolves: the weights (a missing demo
checkpoint is trained here, once, before any job is submitted), the depth
source of the depth-aware corruptions and stored corruption trees; it
computes every card's identity and marks the cards the results folder
already holds.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from ..errors import InputError
from ..options import ExecutionOptions, RunOptions, from_kwargs
from ..results import ResultsStore
from ..suites import Perturbation, Suite, get_suite, with_corruptions, with_levels
from ..vocabulary import Budget, Kind
from .context import HARNESS_VERSION, Context, RunSetup, keep, planned_context
from .weights import warn_unverified

__all__ = ["HARNESS_VERSION", "Job", "Plan", "plan", "plan_run", "run_suite"]


@dataclass(frozen=True)
class Job:
    """One card to measure."""

    setup: RunSetup
    suite: tuple[str, str]  # (name, version)
    perturbation: dict  # Perturbation.as_card()
    key: str  # the card's key: a finished job is a card with this key
    index: int  # position in its suite (for progress lines)
    of: int  # the suite's size

    @property
    def label(self) -> str:
        return self.as_perturbation().label

    def as_perturbation(self) -> Perturbation:
        p = self.perturbation
        return Perturbation(p["kind"], p["name"], p["level"], dict(p["params"]))

    def as_dict(self) -> dict:
        return {"key": self.key, "suite": list(self.suite), "perturbation": self.perturbation,
                "setup": asdict(self.setup)}


@dataclass
class Plan:
    """The jobs of one (model, suite, data, seed) run, in suite order, and
    which of them the results folder already holds."""

    jobs: list[Job]
    done: set[str]
    stubs: list[dict]
    model: Any = None  # the adapter object of a run given one (local executor only)
    store: ResultsStore | None = None  # the results folder, listed once per run

    @property
    def todo(self) -> list[Job]:
        return [j for j in self.jobs if j.key not in self.done]


def plan_run(model, suite: str | Suite = "clean", data: str = "synthetic", *, progress: bool = True,
             store: ResultsStore | None = None, plan_device: str | None = None, **options) -> Plan:
    """The jobs of running ``suite`` on ``model`` over ``data``; ``options``
    are RunOptions / ExecutionOptions fields (as for `benchmark`)."""
    run, execution, _ = from_kwargs(model, suite, data, options)
    return plan(run, execution, progress=progress, store=store, plan_device=plan_device)


def run_suite(run: RunOptions) -> Suite:
    """The run's suite, with its --severities / --eps levels and its --corruptions selection."""
    suite = get_suite(run.suite) if isinstance(run.suite, str) else run.suite
    return with_corruptions(with_levels(suite, run.severities, run.eps), run.corruptions)


def with_depth_source(suite: Suite, spec: str, ctx: Context) -> Suite:
    """The suite with its depth-aware corruptions naming their depth source
    (checked here, before any compute: a split without depth, or the model
    under test as its own source, is an input error)."""
    import corruptions

    if not any(p.name in corruptions.DEPTH_NAMES for p in suite.perturbations):
        return suite
    from ..measure.scene_depth import resolve_source

    params = resolve_source(spec, ctx.model_card, ctx.dataset, ctx.indices[0])
    return replace(suite, perturbations=tuple(
        replace(p, params={**p.params, **params}) if p.name in corruptions.DEPTH_NAMES else p
        for p in suite.perturbations))


def with_stored_corruptions(suite: Suite, root: str | None, ctx: Context) -> Suite:
    """The suite with its (2D) corruptions read from a stored tree (checked here, before any compute)."""
    import corruptions

    if root is None:
        return suite
    from .export import stored_params

    wanted = [p for p in suite.perturbations if p.kind == Kind.CORRUPTION and p.name not in corruptions.DEPTH_NAMES]
    if not wanted:
        raise InputError(f"--corrupted-from: suite {suite.name!r} has no corruptions to read")
    params = stored_params(root, [(p.name, float(p.level)) for p in wanted], sample_ids(ctx),
                           tuple(ctx.adapter.input_size))
    return replace(suite, perturbations=tuple(
        replace(p, params={**p.params, **params[(p.name, float(p.level))]}) if p in wanted else p
        for p in suite.perturbations))


def sample_ids(ctx: Context) -> list[str]:
    """The ids of the run's samples (datasets that know them without reading images answer `sample_id`)."""
    ds = ctx.dataset
    if hasattr(ds, "sample_id"):
        return [ds.sample_id(i) for i in ctx.indices]
    return [ds[i].id for i in ctx.indices]


def with_budget(suite: Suite, budget: str) -> Suite:
    """The suite's worst-case cards at ``budget`` (fast ones are named worst_case_fast)."""
    from ..suites import BUDGETS, worst_case_perturbation

    if budget not in BUDGETS:
        raise InputError(f"--budget: expected one of {', '.join(BUDGETS)}, got {budget!r}")
    if budget == Budget.STANDARD:
        return suite
    return replace(suite, perturbations=tuple(
        worst_case_perturbation(p.level, budget) if p.name == "worst_case" else p for p in suite.perturbations))


def plan(run: RunOptions, execution: ExecutionOptions | None = None, *, progress: bool = True,
         store: ResultsStore | None = None, plan_device: str | None = None) -> Plan:
    """The jobs of a run. Resolves the weights here (trains a missing demo
    checkpoint once). ``plan_device``: where to build the model for planning
    (default the run's device; a Ray driver without a GPU plans on 'cpu')."""
    from ..data.spec import parse_spec

    execution = execution or ExecutionOptions()
    suite = run_suite(run)
    parse_spec(run.data)
    obj = None if isinstance(run.model, str) else run.model
    setup = RunSetup.of(run, execution)
    device = run.device
    ctx = planned_context(replace(setup, run=replace(setup.run, device=plan_device or device)), obj, progress)
    setup = replace(ctx.setup, run=replace(ctx.setup.run, device=device))  # the resolved weights, the run's device
    suite = with_depth_source(suite, run.corruption_depth, ctx)
    suite = with_stored_corruptions(suite, run.corrupted_from, ctx)
    suite = with_budget(suite, run.budget)
    suite_card = (suite.name, suite.version)
    store = store or ResultsStore(setup.run.results)
    jobs, stubs, done = [], [], set()
    for i, p in enumerate(suite.perturbations, 1):
        stub = ctx.stub(suite_card, p)
        stubs.append(stub)
        jobs.append(Job(setup, suite_card, p.as_card(), stub["key"], i, len(suite.perturbations)))
        if ctx.verified and store.lookup(stub) is not None:
            done.add(stub["key"])
    if not ctx.verified:
        warn_unverified(ctx.model_card["name"])
    if len(done) < len(jobs):  # the adapter contract, on the first batch, before any job (measure/contract.py)
        from ..measure.contract import probe

        probe(ctx.adapter, ctx.dataset, ctx.indices)
    if (plan_device or device) == device:  # the local executor reuses this context under the jobs' setup
        keep(replace(ctx, setup=setup), obj)
    return Plan(jobs, done, stubs, obj, store)
