"""robustbench-sfm: how robust is a self-supervised depth / SfM model?

Public API (docs/ARCHITECTURE.md): register_model, create_model, load_model, list_models, benchmark, report, compare,
CallableAdapter, and the submodules metrics, data, results (load_cards), options.
"""
from .options import options_signature  # light: dataclasses and argparse, no torch

__version__ = "0.1.0"

# the adapter (torch) loads on first use: `rbsfm --help` and the listings never import torch
_LAZY = {"CallableAdapter": "adapter", "ModelAdapter": "adapter", "as_adapter": "adapter",
         "create_model": "registry", "list_models": "registry", "register_model": "registry",
         "load_model": "loader"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'robustbench_sfm' has no attribute {name!r}")


def report(results: str = "results", out: str = "reports", **kwargs) -> list:
    """Render the report of the cards under ``results`` into ``out`` (as `rbsfm report`); the files written."""
    from .reporting.report import render_report

    return render_report(results, out, **kwargs)


def compare(a: str, b: str, results: str = "results", metric: str | None = None, **kwargs) -> dict:
    """Model ``a`` against ``b`` per shared perturbation, paired (as `rbsfm compare`):
    {'rows': differences with their intervals, 'drops': robustness drops}."""
    from .reporting.compare import compare_models

    return compare_models(results, a, b, metric, **kwargs)


@options_signature  # every RunOptions / ExecutionOptions field shown as a keyword (options.py: no torch)
def benchmark(model, suite="clean", data="synthetic", *, progress=True, **kwargs):
    """Run a suite on a model over a dataset; one result card per perturbation.
    Returns a pandas DataFrame of the cards (see robustbench_sfm.harness.runner;
    the keyword options are RunOptions / ExecutionOptions fields, options.py)."""
    from .harness.runner import benchmark as _benchmark

    return _benchmark(model, suite, data, progress=progress, **kwargs)


__all__ = [
    "__version__", "ModelAdapter", "CallableAdapter", "as_adapter",
    "register_model", "create_model", "load_model", "list_models", "benchmark", "report", "compare",
]
