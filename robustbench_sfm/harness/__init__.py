"""The harness: a run -> jobs (one per card) -> passes on an executor -> cards.

    plan.py       (model, suite, data, options) -> Jobs, one per card, which exist, and the context
                  it opened; the only step that resolves weights (the loader, robustbench_sfm/loader.py)
    context.py    RunSetup (what a job carries) and the Context built from it (planned_context for
                  planning, open_context for a worker process)
    executors.py  where passes of jobs run: in-process (with the plan's context), --jobs N processes, Ray
    job.py        one pass: measure its cards (measure/) and write each atomically
    runner.py     benchmark() / run_benchmark() / run_plans(): the above; the cards it measured
    sweep.py      sweep files: many runs in one TOML file
    export.py     the KITTI-C-style export of the corrupted images

The harness imports the measuring code (measure/); the measuring code never
imports the harness, and reporting/ imports neither.
"""
from .plan import plan_run
from .runner import benchmark, run_benchmark, run_plans

__all__ = ["benchmark", "plan_run", "run_benchmark", "run_plans"]
