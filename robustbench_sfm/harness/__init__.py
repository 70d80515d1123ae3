"""The harness: a run -> jobs (one per card) -> passes on an executor -> cards.

    plan.py       (model, suite, data, options) -> Jobs, one per card, and which exist;
                  the only step that resolves weights (and may train a demo checkpoint)
    weights.py    where a run's weights come from (resolve_model: planning only) and their identity
    context.py    RunSetup (what a job carries) and the Context a process opens from it (open_model: a worker)
    executors.py  where passes of jobs run: local, --jobs N processes, Ray tasks
    job.py        one pass: measure its cards (measure/) and write each atomically
    runner.py     benchmark() / run_benchmark() / run_plans(): the above, then checks across a suite
    sweep.py      sweep files: many runs in one TOML file
    export.py     the KITTI-C-style export of the corrupted images

The harness imports the measuring code (measure/); the measuring code never
imports the harness, and reporting/ imports neither.
"""
from .plan import plan_run
from .runner import benchmark, run_benchmark, run_plans

__all__ = ["benchmark", "plan_run", "run_benchmark", "run_plans"]
