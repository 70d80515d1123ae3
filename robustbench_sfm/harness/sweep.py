"""Sweep files: many models x datasets x suites x seeds in one TOML file.

    results = "results"              # relative paths are relative to this file
    suites = ["clean", "corruptions"]
    seeds = [0]                      # optional (default [0])
    limit = 8                        # optional: the first N samples
    severities = "1,3,5"             # optional: corruption severities (suites with corruptions)
    corruptions = ["fog", "snow"]    # optional: only these corruptions (suites with corruptions)
    eps = "1,4"                      # optional: attack eps (suites with attacks)
    device = "cpu"                   # optional; also batch_size, workers, alignment, threads
    releases = "cached"              # optional: only the runs whose release (--weights) is already in the
                                     # cache (the others are listed as left out); default "all" fetches them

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
an InputError naming the file and the key. Which keys exist, and where, is
declared with the options themselves (robustbench_sfm/options.py).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..options import ExecutionOptions, RunOptions, sweep_field, sweep_keys

TOP_OPTIONS = {**sweep_keys(RunOptions, "top"), **sweep_keys(ExecutionOptions, "top")}
TOP_KEYS = {**TOP_OPTIONS, "suites": list, "seeds": list, "executor": dict, "models": list, "datasets": list,
            "releases": str}
RELEASES = ("all", "cached")
MODEL_KEYS = sweep_keys(RunOptions, "model")
DATASET_KEYS = sweep_keys(RunOptions, "dataset")
EXECUTOR_KEYS = sweep_keys(ExecutionOptions, "executor")


@dataclass
class Sweep:
    source: Path
    results: str
    runs: list[RunOptions]  # one per (model, dataset, suite, seed)
    executor: dict = field(default_factory=dict)  # the file's execution options (top-level threads included)
    left_out: list = field(default_factory=list)  # (model, release) of the runs `releases = "cached"` left out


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


def _relative(path: str | None, base: Path) -> str | None:
    if path is None:
        return None
    p = Path(path).expanduser()
    return str(p if p.is_absolute() else base / p)


def _data_spec(spec: str, base: Path) -> str:
    kind, sep, path = spec.partition(":")
    if not sep or kind == "synthetic":  # synthetic:HxW is a size, not a path
        return spec
    return f"{kind}:{_relative(path, base)}"


def _load(source: Path) -> dict:
    """The file's TOML table, its top-level keys checked."""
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
    return doc


def _executor_table(doc: dict, source: Path) -> dict:
    """The [executor] table and the top-level execution keys, as ExecutionOptions fields."""
    executor = {sweep_field(ExecutionOptions, "executor", k): v for k, v in doc.get("executor", {}).items()
                if k in EXECUTOR_KEYS}
    _check(doc.get("executor", {}), EXECUTOR_KEYS, "executor.", source)
    for name in sweep_keys(ExecutionOptions, "top"):
        if name in doc:
            executor[name] = doc[name]
    return executor


def _common(doc: dict, source: Path) -> dict:
    """The top-level run options every run of the file shares (levels as the strings the CLI takes)."""
    common = {k: doc[k] for k in sweep_keys(RunOptions, "top") if k in doc and k != "results"}
    for key in ("severities", "eps"):
        if key in common:
            common[key] = str(common[key])
    if isinstance(common.get("corruptions"), list):
        if not all(isinstance(n, str) for n in common["corruptions"]):
            raise InputError(f"{source}: corruptions = {common['corruptions']!r} should list corruption names")
        common["corruptions"] = ",".join(common["corruptions"])
    return common


def _model_entry(m: dict, i: int, base: Path, source: Path) -> dict:
    """One [[models]] entry as RunOptions fields (a checkpoint path relative to the file)."""
    from ..registry import get_spec

    _check_entry(m, MODEL_KEYS, f"models[{i}]", "name", source)
    get_spec(m["name"])
    model = {sweep_field(RunOptions, "model", k): v for k, v in m.items()}
    if model.get("checkpoint") not in (None, "demo"):
        model["checkpoint"] = _relative(model["checkpoint"], base)
    return model


def _dataset_entry(d: dict, j: int, base: Path, source: Path) -> dict:
    """One [[datasets]] entry as RunOptions fields (paths relative to the file; RunOptions checks the spec)."""
    _check_entry(d, DATASET_KEYS, f"datasets[{j}]", "data", source)
    dataset = {sweep_field(RunOptions, "dataset", k): v for k, v in d.items()}
    dataset["data"] = _data_spec(d["data"], base)
    if dataset.get("split_file"):
        dataset["split_file"] = _relative(dataset["split_file"], base)
    return dataset


def read_sweep(path: str | Path) -> Sweep:
    """The runs of a sweep file (nothing is loaded or trained yet)."""
    from ..suites import get_suite

    source = Path(path)
    doc = _load(source)
    base = source.resolve().parent
    executor = _executor_table(doc, source)
    suites = []
    for name in doc["suites"]:
        if not isinstance(name, str):
            raise InputError(f"{source}: suites = {doc['suites']!r} should list suite names")
        suites.append(get_suite(name))
    seeds = doc.get("seeds", [0])
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise InputError(f"{source}: seeds = {seeds!r} should be a list of integers")
    results = _relative(doc.get("results", "results"), base)
    common = _common(doc, source)
    if common.get("corrupted_from"):  # a stored tree's folder, relative to the file like every path in it
        common["corrupted_from"] = _relative(common["corrupted_from"], base)
    runs = []
    for i, m in enumerate(doc["models"]):
        model = _model_entry(m, i, base, source)
        for j, d in enumerate(doc["datasets"]):
            dataset = _dataset_entry(d, j, base, source)
            for suite in suites:
                kinds = {p.kind for p in suite.perturbations}
                levels = {"severities": common.get("severities") if "corruption" in kinds else None,
                          "corruptions": common.get("corruptions") if "corruption" in kinds else None,
                          "eps": common.get("eps") if "attack" in kinds else None}
                for seed in seeds:
                    try:
                        runs.append(RunOptions(**{**common, **model, **dataset, **levels, "suite": suite,
                                                  "seed": seed, "results": results}))
                    except InputError as exc:  # a value RunOptions refuses (a range, a spec, a level): name the file
                        raise InputError(f"{source}: {exc}") from None
    which = doc.get("releases", "all")
    if which not in RELEASES:
        raise InputError(f"{source}: releases = {which!r}: expected one of {', '.join(RELEASES)}")
    left_out = []
    if which == "cached":  # the runs whose release is not fetched yet wait for `rbsfm weights --fetch NAME`
        from ..models.releases import get_release, status

        cached = [r for r in runs if r.weights is None or status(get_release(r.weights)) == "fetched"]
        left_out = sorted({(r.model, r.weights) for r in runs if r not in cached})
        runs = cached
    return Sweep(source, results, runs, executor, left_out)


def executor_options(sweep: Sweep, overrides: dict[str, Any]) -> ExecutionOptions:
    """The execution options: the file's [executor] table (and top-level
    threads), then the command line's (non-None) flags."""
    values = {**sweep.executor, **{k: v for k, v in overrides.items() if v is not None}}
    return ExecutionOptions(**values)


def describe_pending(run: RunOptions) -> str | None:
    """Why a run cannot be planned without side effects (its demo checkpoint is
    not trained yet), or None. A dry run lists such runs without training."""
    from ..data.spec import spec_kind
    from ..loader import uses_demo_checkpoint
    from ..registry import get_spec
    from ..training.demo_zoo import demo_available

    spec = get_spec(run.model)
    if uses_demo_checkpoint(spec, run.checkpoint, spec_kind(run.data), run.random_weights) \
            and spec.demo_weights and not demo_available(spec.name):
        return f"demo checkpoint of {spec.name} not trained yet"
    return None
