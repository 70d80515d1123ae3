"""Random draws from an explicit generator only (never global state, never OS entropy).

`rng` may be a `numpy.random.Generator`, an int seed, or a legacy
`numpy.random.RandomState`. The last exists for the fidelity tests: a
RandomState seeded like NumPy's global generator yields exactly the draws
imagecorruptions makes, in the same order, so outputs can be compared.
"""
from __future__ import annotations

import numpy as np

DEFAULT_SEED = 0
RngLike = int | np.integer | np.random.Generator | np.random.RandomState | None


def as_rng(rng: RngLike) -> np.random.Generator | np.random.RandomState:
    if rng is None:
        return np.random.default_rng(DEFAULT_SEED)
    if isinstance(rng, (np.random.Generator, np.random.RandomState)):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        if rng < 0:
            raise ValueError(f"rng: an int seed must be >= 0, got {rng}")
        return np.random.default_rng(int(rng))
    raise ValueError(
        f"rng: expected a numpy.random.Generator, an int seed or None, got {type(rng).__name__}"
    )


def integers(rng, low: int, high: int, size=None):
    """Integers in [low, high), as RandomState.randint / Generator.integers."""
    if isinstance(rng, np.random.RandomState):
        return rng.randint(low, high, size=size)
    return rng.integers(low, high, size=size)
