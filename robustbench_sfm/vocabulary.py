"""The closed vocabularies of a run and its cards, each declared once.

They are StrEnums: a member *is* its string (``Kind.CLEAN == "clean"``, JSON
writes "clean"), so cards, sweep files and command lines keep their plain
words, while the code names a member and a misspelling fails at import
instead of matching nothing.
"""
from __future__ import annotations

from enum import StrEnum


class Kind(StrEnum):
    """What a perturbation is (a card's ``perturbation.kind``)."""

    CLEAN = "clean"
    CORRUPTION = "corruption"
    ATTACK = "attack"
    EFFICIENCY = "efficiency"


class Origin(StrEnum):
    """Where a model's weights came from (a card's ``model.weights``, the name cards have always used)."""

    CHECKPOINT = "checkpoint"  # a file the user named
    RELEASE = "release"  # release weights by name (models/releases.toml), fetched into the cache
    DEMO = "demo"  # the demo checkpoint, trained on the synthetic world
    RANDOM = "random"  # a bundled model with --random-weights (never ranked)
    PLUGIN = "plugin"  # a plugin's own


class Budget(StrEnum):
    """The worst-case ensemble's budget (suites.BUDGETS sizes each)."""

    STANDARD = "standard"
    FAST = "fast"
    THOROUGH = "thorough"


class Executor(StrEnum):
    """Where a run's jobs execute (harness/executors.py)."""

    LOCAL = "local"
    RAY = "ray"


class Status(StrEnum):
    """A gate finding's verdict (reporting/gate.py: `rbsfm check`)."""

    OK = "ok"
    REGRESSION = "regression"
    IMPROVEMENT = "improvement"
    MISSING = "missing"
    STALE = "stale"  # the card exists only under other protocol or suite versions: never compared
    CHECKPOINT_CHANGED = "checkpoint_changed"
    NEW = "new"  # a card the baseline does not know
    WITHIN_NOISE = "within_noise"  # beyond tolerance, but not resolved (--rule noise)
