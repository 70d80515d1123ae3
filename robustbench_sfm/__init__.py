"""robustbench-sfm: how robust is a self-supervised depth / SfM model?

Public API (docs/ARCHITECTURE.md): register_model, create_model, list_models, benchmark,
CallableAdapter, and the submodules metrics, data, results (load_cards), options.
"""
__version__ = "0.1.0"

from .adapter import CallableAdapter, ModelAdapter, as_adapter  # noqa: E402
from .registry import create_model, list_models, register_model  # noqa: E402


def benchmark(model, suite="clean", data="synthetic", **kwargs):
    """Run a suite on a model over a dataset; one result card per perturbation.
    Returns a pandas DataFrame of the cards (see robustbench_sfm.harness.runner;
    the keyword options are RunOptions / ExecutionOptions fields, options.py)."""
    from .harness.runner import benchmark as _benchmark

    return _benchmark(model, suite, data, **kwargs)


__all__ = [
    "__version__", "ModelAdapter", "CallableAdapter", "as_adapter",
    "register_model", "create_model", "list_models", "benchmark",
]
