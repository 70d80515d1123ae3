"""Planning a run: (model, suite, data, options) -> jobs, one per card.

A `Job` is a plain, picklable description of one card: the run's `RunSetup`
(model name, resolved checkpoint, data, options), the suite and the
perturbation. It holds no tensors and no open files, so it can cross a
process or a Ray node; `prepare(setup)` rebuilds the expensive shared parts
(adapter, dataset, card identity) where the job runs, once per process.

`plan_run` resolves the weights in the calling process (a missing demo
checkpoint is trained here, once, before any job is submitted), computes
every card's identity and marks the cards the results folder already holds.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import torch

from ..adapter import ModelAdapter, as_adapter
from ..cards import make_card
from ..errors import InputError
from ..losses import LossConfig
from ..measure.depth_scoring import protocol_of
from ..measure.trajectory import has_trajectories
from ..options import ExecutionOptions, RunOptions, from_kwargs
from ..results import ResultsStore
from ..suites import Perturbation, Suite, get_suite, with_corruptions, with_levels

HARNESS_VERSION = "1"
DEMO_CHECKPOINT = "demo"  # --checkpoint demo: the synthetic-trained demo checkpoint, on any data


# ----------------------------------------------------------------- resolving
def uses_demo_checkpoint(spec, checkpoint: str | None, data_kind: str, random_weights: bool) -> bool:
    """Whether a model (its registry spec) runs on its demo checkpoint: when
    asked for by name, or by default for a bundled model on synthetic data."""
    return checkpoint == DEMO_CHECKPOINT or (checkpoint is None and spec.source == "bundled"
                                             and data_kind == "synthetic" and not random_weights)


def resolve_model(model, checkpoint: str | None, data_kind: str, device: str, progress: bool,
                  random_weights: bool = False, seed: int = 0, release: str | None = None, train: bool = True
                  ) -> tuple[ModelAdapter, str]:
    """An adapter from a name or an object, and where its weights come from:
    'checkpoint' (a file the user named), 'release' (release weights by
    name, fetched into the cache: models/releases.py), 'demo' (the cached
    demo checkpoint: the default on synthetic, `--checkpoint demo`
    elsewhere), 'random' (a bundled model with --random-weights) or 'plugin'
    (a plugin's own).

    A bundled model on real data needs its weights named: without them its
    numbers would come from random initialisation, so that is an input error.
    Random weights are drawn from ``seed`` (the run's): the same seed, the same
    weights (and so the same weights digest), another seed, other weights.
    ``train`` False (a worker): a demo checkpoint missing here is an error, never trained."""
    weights = "checkpoint"
    if release is not None:
        if not isinstance(model, str):
            raise InputError(f"--weights {release}: release weights load into a registered model by name, "
                             "not into an adapter object")
        if random_weights:
            raise InputError("--random-weights and --weights exclude each other")
        if checkpoint is not None:
            raise InputError(f"--weights {release} and --checkpoint {checkpoint} exclude each other")
        from ..registry import create_model

        return create_model(model, weights=release, progress=progress).to(device).eval(), "release"
    if isinstance(model, str):
        from ..registry import create_model, get_spec

        spec = get_spec(model)
        bundled = spec.source == "bundled"
        if random_weights and checkpoint is not None:
            raise InputError("--random-weights and --checkpoint exclude each other")
        if uses_demo_checkpoint(spec, checkpoint, data_kind, random_weights):
            if not bundled:
                raise InputError(f"--checkpoint demo: {spec.name} is not a bundled model, it has no demo checkpoint")
            from ..training.demo_zoo import demo_checkpoint

            checkpoint, weights = str(demo_checkpoint(spec.name, progress=progress, train=train)), "demo"
        elif checkpoint is None and bundled and not random_weights:
            raise InputError(
                f"{spec.name} is a bundled model and no --checkpoint was given: on {data_kind} data its weights "
                f"would be random. Pass --checkpoint PATH (a release or your own training), --checkpoint demo "
                f"(the checkpoint trained on the synthetic world), or --random-weights for a smoke test")
        elif checkpoint is None:
            weights = "random" if bundled else "plugin"
        if weights == "random":
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(seed))
                adapter = create_model(model, checkpoint=None)
        else:
            adapter = create_model(model, checkpoint=checkpoint)
    else:
        adapter = as_adapter(model)
        weights = "checkpoint" if checkpoint is not None else "plugin"
    if checkpoint is not None and getattr(adapter, "checkpoint_sha256", None) is None:
        from ..files import file_sha256, paths_sha256

        p = Path(checkpoint)
        adapter.checkpoint_sha256 = paths_sha256(sorted(p.iterdir())) if p.is_dir() else file_sha256(p)
        adapter.checkpoint_path = str(p)
    return adapter.to(device).eval(), weights


def model_identity(adapter: ModelAdapter, weights: str) -> dict:
    """The card's `model` part: the digest of the tensors that compute the
    numbers (digests.weights_sha256, after loading, whatever the origin) is
    the identity; the checkpoint file's sha256 and path are provenance."""
    from ..digests import weights_sha256

    digest, how = weights_sha256(adapter.modules(), getattr(adapter, "fingerprint", None))
    path = getattr(adapter, "checkpoint_path", None)
    return {"name": adapter.name, "weights_sha256": digest, "identity": how,
            "checkpoint_sha256": getattr(adapter, "checkpoint_sha256", None),
            "checkpoint": None if path is None else portable_path(path), "weights": weights,
            "config": adapter.config(), "capabilities": sorted(adapter.capabilities),
            **({"release": dict(adapter.release)} if getattr(adapter, "release", None) else {}),
            **({"meta": dict(adapter.meta)} if getattr(adapter, "meta", None) else {})}


def portable_path(path: str) -> str:
    """A path as a card names it: shipped package data as `package:<path in
    the package>` and the user cache as `cache:<path in it>`, so a committed
    card holds no folder of the machine that measured it; a user's own path
    as given."""
    from ..cache import cache_dir

    p = Path(path).resolve()
    package = Path(__file__).resolve().parents[1]
    for prefix, root in (("package:" + package.name + "/", package), ("cache:", cache_dir().resolve())):
        try:
            return prefix + p.relative_to(root).as_posix()
        except ValueError:
            continue
    return str(path)


_WARNED_UNVERIFIED: set[str] = set()


def warn_unverified(name: str) -> None:
    """Once per model name and process: its cards cannot be found again."""
    if name in _WARNED_UNVERIFIED:
        return
    _WARNED_UNVERIFIED.add(name)
    import warnings

    warnings.warn(f"model {name!r} has no tensors to identify it by and declares no fingerprint: its cards are "
                  "marked identity 'unverified' and measured again on every run. Give it one: "
                  "CallableAdapter(..., modules=[net]) or CallableAdapter(..., fingerprint='my-model-v3') "
                  "(an adapter attribute `fingerprint` for entry points)", UserWarning, stacklevel=3)


def dataset_identity(dataset, data: str, split: str, split_file: str | None, progress: bool = False) -> dict:
    """What the card says about the data, and the key string that separates
    different data under the same name (generator version, split file, and
    for data read from disk the digest of every file its split reads:
    relative paths, sizes and bytes; digests.files_sha256, cached)."""
    kind = data.partition(":")[0]
    ident = {"name": kind, "split": split, "spec": data}
    key = kind
    if hasattr(dataset, "version"):
        ident["version"] = dataset.version()
        ident["size"] = list(dataset.size)
        key += f"@{ident['version']}@{dataset.size[0]}x{dataset.size[1]}"
    if split_file:
        with open(split_file, "rb") as f:
            ident["split_file_sha256"] = hashlib.sha256(f.read()).hexdigest()
        key += "@" + ident["split_file_sha256"][:12]
    if hasattr(dataset, "files"):
        import sys
        import time

        from ..digests import default_cache, files_sha256

        files, cache = dataset.files(), default_cache()
        before, t0 = cache.hashed, time.perf_counter()
        ident["files_sha256"] = files_sha256(dataset.root, files, cache)
        ident["n_files"] = len(files)
        if progress and cache.hashed > before:  # said only when files were read (the first plan, or changed files)
            print(f"rbsfm: data identity: hashed {cache.hashed - before} of {len(files)} files of {data} split "
                  f"{split!r} ({time.perf_counter() - t0:.1f} s; remembered for the next run)", file=sys.stderr)
        key += "@" + ident["files_sha256"][:12]
    ident["key"] = key
    return ident



# ----------------------------------------------------------------- what a job carries
@dataclass(frozen=True)
class RunSetup(RunOptions):
    """Everything a worker needs to rebuild a run's shared parts: the run's
    options (without its suite, which the jobs carry one perturbation at a
    time) and what planning resolved: ``checkpoint`` is a real path (never
    'demo'), ``weights_from`` says where it came from, ``threads`` is the torch
    thread count of each job (None: the process default)."""

    weights_from: str | None = None  # demo | checkpoint | release | random | plugin (set by planning)
    threads: int | None = None

    @classmethod
    def of(cls, run: RunOptions, execution: ExecutionOptions) -> RunSetup:
        from ..data.spec import default_split

        values = {f.name: getattr(run, f.name) for f in fields(RunOptions)}
        values.update(model=run.model if isinstance(run.model, str) else getattr(run.model, "name", "model"),
                      suite=None, severities=None, eps=None, split=run.split or default_split(run.data),
                      results=str(run.results))
        return cls(**values, threads=execution.threads)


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
class Context:
    """A run's shared parts in one process: the model, the data, the card identity."""

    setup: RunSetup
    adapter: ModelAdapter
    weights: str
    dataset: Any
    proto: Any
    indices: list[int]
    trajectory: str | None
    ident: dict
    model_card: dict
    loss_config: LossConfig = field(default_factory=LossConfig)

    @property
    def verified(self) -> bool:
        """Whether the model's identity comes from its content (weights or a
        declared fingerprint): only then can a card of it be found again."""
        return self.model_card.get("weights_sha256") is not None

    def protocol_card(self, suite: tuple[str, str]) -> dict:
        proto = self.proto
        return {"name": proto.name, "version": f"{proto.name}:{proto.version};suite:{suite[1]};"
                f"harness:{HARNESS_VERSION}" + (f";pose:{self.trajectory}" if self.trajectory else ""),
                "params": proto.metric_kwargs(), "resize": proto.resize}

    def stub(self, suite: tuple[str, str], p: Perturbation) -> dict:
        """The card without outcomes: what identifies it (its key)."""
        dataset = {"name": self.ident["key"], "split": self.setup.split}
        if self.ident.get("images"):
            dataset["images"] = self.ident["images"]
        return make_card(model=self.model_card, dataset=dataset,
                         perturbation=p.as_card(), protocol=self.protocol_card(suite), seed=self.setup.seed,
                         metrics={}, n_images=0)


_CONTEXTS: OrderedDict[tuple, Context] = OrderedDict()
_KEEP = 2  # contexts kept per process: a worker usually runs many cards of one or two models


def _file_signature(path: str | None) -> tuple:
    """(name, size, mtime_ns) of a checkpoint file or of a release folder's files:
    a kept context is rebuilt when the weights file changed under it."""
    if path is None or path == DEMO_CHECKPOINT:
        return ()
    p = Path(path)
    files = sorted(p.iterdir()) if p.is_dir() else [p] if p.exists() else []
    return tuple((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files if f.is_file())


def _fresh(ctx: Context, model: Any, progress: bool) -> Context:
    """A kept context with its identities checked again: an adapter object's
    weights may have changed since (a notebook that trains between runs), and
    so may the data's files (their digests are cached: only stat calls)."""
    changes = {}
    if model is not None:
        card = model_identity(ctx.adapter, ctx.weights)
        if card != ctx.model_card:
            changes["model_card"] = card
    if "files_sha256" in ctx.ident:
        s = ctx.setup
        ident = {**dataset_identity(ctx.dataset, s.data, s.split, s.split_file, progress),
                 **({"images": ctx.ident["images"]} if "images" in ctx.ident else {})}
        if ident != ctx.ident:
            changes["ident"] = ident
    if not changes:
        return ctx
    fresh = replace(ctx, **changes)
    for k, v in _CONTEXTS.items():
        if v is ctx:
            _CONTEXTS[k] = fresh
    return fresh


def prepare(setup: RunSetup, model: Any = None, progress: bool = False, *, train: bool = False) -> Context:
    """The run's shared parts, built once per process (``model``: an adapter
    object used instead of ``setup.model``; only the local executor has one).
    Only planning trains (``train``, a demo checkpoint missing from the cache);
    a worker opens what the plan resolved and is refused rather than train."""
    from ..data.spec import open_dataset, parse_spec

    cache_key = (setup, id(model) if model is not None else None, _file_signature(setup.checkpoint))
    if cache_key in _CONTEXTS:
        _CONTEXTS.move_to_end(cache_key)
        return _fresh(_CONTEXTS[cache_key], model, progress)
    kind, _ = parse_spec(setup.data)
    if setup.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available (torch.cuda.is_available() is False)")
    adapter, weights = resolve_model(model if model is not None else setup.model, setup.checkpoint, kind,
                                     setup.device, progress, setup.random_weights, setup.seed, setup.weights, train)
    weights = setup.weights_from or weights
    kw = {"size": tuple(adapter.input_size)} if kind == "synthetic" else {}
    if setup.split_file:
        kw["split_file"] = setup.split_file
    dataset = open_dataset(setup.data, setup.split, **kw)
    proto = protocol_of(dataset, setup.protocol)
    n = len(dataset) if setup.limit is None else min(int(setup.limit), len(dataset))
    if n == 0:
        raise InputError(f"{setup.data} split {setup.split!r} has no samples")
    trajectory = None
    if has_trajectories(dataset, n) and "pose" in adapter.capabilities:
        trajectory = setup.alignment or "scale"
    elif setup.alignment is not None:
        why = "the model has no pose" if "pose" not in adapter.capabilities else (
            f"{setup.data} split {setup.split!r} has no consecutive frames with GT poses "
            "(try --split odom on synthetic)")
        raise InputError(f"--alignment {setup.alignment}: pose metrics need a trajectory, but {why}")
    model_card = model_identity(adapter, weights)
    mt_depth = adapter.config().get("depth", {}).get("type") == "mt"
    ident = dataset_identity(dataset, setup.data, setup.split, setup.split_file, progress)
    if n < len(dataset):  # a limited run measures other images than the whole split: part of the identity
        ident["images"] = f"first{n}"
    ctx = Context(setup, adapter, weights, dataset, proto, list(range(n)), trajectory, ident, model_card,
                  LossConfig(upsample="nearest" if mt_depth else "bilinear"))
    _CONTEXTS[cache_key] = ctx
    while len(_CONTEXTS) > _KEEP:
        _CONTEXTS.popitem(last=False)
    return ctx


# ----------------------------------------------------------------- plans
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

    wanted = [p for p in suite.perturbations if p.kind == "corruption" and p.name not in corruptions.DEPTH_NAMES]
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
    if budget == "standard":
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
    device = setup.device
    ctx = prepare(replace(setup, device=plan_device or device), obj, progress, train=True)
    # the jobs carry the resolved weights: a real path, and where it came from (a release by its name: each
    # machine fetches it into its own cache)
    path = None if ctx.weights == "release" else getattr(ctx.adapter, "checkpoint_path", None)
    setup = replace(setup, checkpoint=path, weights_from=ctx.weights)
    suite = with_depth_source(suite, run.corruption_depth, ctx)
    suite = with_stored_corruptions(suite, run.corrupted_from, ctx)
    suite = with_budget(suite, run.budget)
    suite_card = (suite.name, suite.version)
    store = store or ResultsStore(setup.results)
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
        _CONTEXTS[(setup, id(obj) if obj is not None else None, _file_signature(setup.checkpoint))] = \
            replace(ctx, setup=setup)
    return Plan(jobs, done, stubs, obj, store)
