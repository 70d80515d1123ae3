"""Sweep files: many models x datasets x suites x seeds in one TOML file.

    results = "results"              # relative paths are relative to this file
    suites = ["clean", "corruptions"]
    seeds = [0]                      # optional (default [0])
    limit = 8                        # optional: the first N samples
    severities = "1,3,5"             # optional: corruption severities (suites with corruptions)
    eps = "1,4"                      # optional: attack eps (suites with attacks)
    device = "cpu"                   # optional; also batch_size, workers, alignment, threads

    [executor]                       # optional; command-line flags override it
    kind = "ray"                     # local | ray
    jobs = 1                         # local worker processes
    address = "auto"                 # ray; also cpus_per_job, gpus_per_job, max_retries

    [[models]]
    name = "monodepth2"
    checkpoint = "demo"              # optional: a path, "demo", or leave out (see rbsfm run)
    random_weights = false           # optional

    [[datasets]]
    data = "synthetic"               # a data spec, as --data (kitti:PATH: PATH relative to this file)
    split = "test"                   # optional; also split_file, protocol

Read with the standard library's tomllib; every unknown key or wrong type is
an InputError naming the file and the key.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from .errors import InputError

TOP_KEYS = {"results": str, "suites": list, "seeds": list, "limit": int, "severities": (str, int),
            "eps": (str, int, float), "device": str, "batch_size": int, "workers": int, "alignment": str,
            "threads": int, "executor": dict, "models": list, "datasets": list}
MODEL_KEYS = {"name": str, "checkpoint": str, "random_weights": bool}
DATASET_KEYS = {"data": str, "split": str, "split_file": str, "protocol": str}
EXECUTOR_KEYS = {"kind": str, "jobs": int, "address": str, "cpus_per_job": (int, float),
                 "gpus_per_job": (int, float), "max_retries": int}


@dataclass
class Sweep:
    source: Path
    results: str
    runs: list[dict]  # keyword arguments of plan_run, one per (model, dataset, suite, seed)
    executor: dict = field(default_factory=dict)


def _check(table: dict, allowed: dict, where: str, source: Path) -> None:
    for key, value in table.items():
        if key not in allowed:
            raise InputError(f"{source}: unknown key {where + key!r}; valid keys: {', '.join(sorted(allowed))}")
        types = allowed[key] if isinstance(allowed[key], tuple) else (allowed[key],)
        if isinstance(value, bool) and bool not in types or not isinstance(value, types):
            raise InputError(f"{source}: {where}{key} = {value!r} should be "
                             f"{' or '.join(t.__name__ for t in types)}")


def _check_entry(entry: Any, allowed: dict, where: str, required: str, source: Path) -> None:
    """One [[models]] / [[datasets]] entry: a table with its required key and known keys only."""
    if not isinstance(entry, dict):
        raise InputError(f"{source}: {where} should be a table ([[{where.partition('[')[0]}]] with {required} = ...)")
    _check(entry, allowed, f"{where}.", source)
    if required not in entry:
        raise InputError(f"{source}: {where} has no {required}")


def _relative(path: Optional[str], base: Path) -> Optional[str]:
    if path is None:
        return None
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else base / p)


def _data_spec(spec: str, base: Path) -> str:
    kind, sep, path = spec.partition(":")
    if not sep or kind == "synthetic":  # synthetic:HxW is a size, not a path
        return spec
    return f"{kind}:{_relative(path, base)}"


def read_sweep(path: str | Path) -> Sweep:
    """The runs of a sweep file (nothing is loaded or trained yet)."""
    from .data.spec import parse_spec
    from .registry import get_spec
    from .suites import get_suite, with_levels

    source = Path(path)
    try:
        with open(source, "rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"sweep file {source} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML ({exc})") from None
    _check(doc, TOP_KEYS, "", source)
    for key in ("suites", "models", "datasets"):
        if not doc.get(key):
            raise InputError(f"{source}: needs a non-empty `{key}`")
    base = source.resolve().parent
    executor = doc.get("executor", {})
    _check(executor, EXECUTOR_KEYS, "executor.", source)
    suites = []
    for name in doc["suites"]:
        if not isinstance(name, str):
            raise InputError(f"{source}: suites = {doc['suites']!r} should list suite names")
        suite = get_suite(name)
        kinds = {p.kind for p in suite.perturbations}
        sev = doc.get("severities") if "corruption" in kinds else None
        eps = doc.get("eps") if "attack" in kinds else None
        suites.append(with_levels(suite, None if sev is None else str(sev), None if eps is None else str(eps)))
    seeds = doc.get("seeds", [0])
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise InputError(f"{source}: seeds = {seeds!r} should be a list of integers")
    results = _relative(doc.get("results", "results"), base)
    common = {k: doc[k] for k in ("limit", "device", "batch_size", "workers", "alignment", "threads") if k in doc}
    runs = []
    for i, m in enumerate(doc["models"]):
        _check_entry(m, MODEL_KEYS, f"models[{i}]", "name", source)
        get_spec(m["name"])
        checkpoint = m.get("checkpoint")
        if checkpoint not in (None, "demo"):
            checkpoint = _relative(checkpoint, base)
        for j, d in enumerate(doc["datasets"]):
            _check_entry(d, DATASET_KEYS, f"datasets[{j}]", "data", source)
            data = _data_spec(d["data"], base)
            parse_spec(data)
            for suite in suites:
                for seed in seeds:
                    runs.append({"model": m["name"], "suite": suite, "data": data, "split": d.get("split"),
                                 "split_file": _relative(d.get("split_file"), base), "protocol": d.get("protocol"),
                                 "checkpoint": checkpoint, "random_weights": m.get("random_weights", False),
                                 "seed": seed, "results": results, **common})
    return Sweep(source, results, runs, executor)


def executor_options(sweep: Sweep, overrides: dict[str, Any]) -> dict:
    """The executor settings: the file's [executor] table, then the command line's (non-None) flags."""
    opts = {"kind": "local", "jobs": 1, **sweep.executor}
    opts.update({k: v for k, v in overrides.items() if v is not None})
    return opts


def describe_pending(run: dict) -> Optional[str]:
    """Why a run cannot be planned without side effects (its demo checkpoint is
    not trained yet), or None. A dry run lists such runs without training."""
    from .data.spec import parse_spec
    from .plan import uses_demo_checkpoint
    from .registry import get_spec
    from .training.demo_zoo import demo_available

    spec = get_spec(run["model"])
    kind, _ = parse_spec(run["data"])
    if uses_demo_checkpoint(spec, run.get("checkpoint"), kind, run.get("random_weights", False)) \
            and spec.source == "bundled" and not demo_available(spec.name):
        return f"demo checkpoint of {spec.name} not trained yet"
    return None
