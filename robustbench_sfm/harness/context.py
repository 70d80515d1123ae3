"""A run's shared parts in one process: the `Context` a worker opens from
the `RunSetup` its jobs carry.

`RunSetup` is what planning resolved (the run's options, its weights as a
real path and their origin) plus where the jobs execute. Two doors build a
`Context`: `planned_context` (planning's: it resolves the weights, and may
train a missing demo checkpoint, harness/weights.resolve_model) and
`open_context` (a worker's: it opens what the setup records and never
trains or resolves: open_model). Both open the data and compute the
card identity the same way (`build_context`). Contexts are kept per process
(`_CONTEXTS`), so the passes of one run open the model and the data once.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from ..adapter import ModelAdapter, as_adapter
from ..cards import make_card
from ..errors import InputError
from ..losses import LossConfig
from ..measure.depth_scoring import protocol_of
from ..measure.trajectory import has_trajectories
from ..options import ExecutionOptions, RunOptions
from ..suites import Perturbation
from ..vocabulary import Weights
from .weights import DEMO_CHECKPOINT, model_identity, resolve_model, with_checkpoint_digest

HARNESS_VERSION = "1"
# the run options a plan expands into its jobs (each job carries its perturbation): not part of what a worker opens
EXPANDED_INTO_JOBS = ("suite", "severities", "eps", "corruptions")


@dataclass(frozen=True)
class RunSetup:
    """What every job of a run carries: ``run``, the run's options as planning
    resolved them (the model by name, the split named, the fields of
    `EXPANDED_INTO_JOBS` left to the jobs, ``checkpoint`` a real path: never
    'demo'), ``weights_from`` (where the weights came from, set by planning)
    and ``execution``, where the jobs run (threads per job and the rest).
    What a worker opens is ``opens``: the run and its weights, never the
    execution options."""

    run: RunOptions
    execution: ExecutionOptions = field(default_factory=ExecutionOptions)
    weights_from: Weights | None = None

    @classmethod
    def of(cls, run: RunOptions, execution: ExecutionOptions) -> RunSetup:
        from ..data.spec import default_split

        model = run.model if isinstance(run.model, str) else getattr(run.model, "name", "model")
        return cls(replace(run, model=model, split=run.split or default_split(run.data), results=str(run.results),
                           **dict.fromkeys(EXPANDED_INTO_JOBS)), execution)

    @property
    def opens(self) -> tuple[RunOptions, Weights | None]:
        """What builds this setup's Context (the key of the kept contexts and of a pass's grouping)."""
        return self.run, self.weights_from

    def resolved(self, checkpoint: str | None, weights_from: Weights) -> RunSetup:
        """The setup as planning resolved its weights."""
        return replace(self, run=replace(self.run, checkpoint=checkpoint), weights_from=weights_from)


@dataclass
class Context:
    """A run's shared parts in one process: the model, the data, the card identity."""

    setup: RunSetup
    adapter: ModelAdapter
    weights: Weights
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
        dataset = {"name": self.ident["name"], "split": self.setup.run.split}
        if self.ident.get("images"):
            dataset["images"] = self.ident["images"]
        return make_card(model=self.model_card, dataset=dataset,
                         perturbation=p.as_card(), protocol=self.protocol_card(suite), seed=self.setup.run.seed,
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


def _cache_key(setup: RunSetup, model: Any) -> tuple:
    return (setup.opens, id(model) if model is not None else None, _file_signature(setup.run.checkpoint))


def keep(ctx: Context, model: Any = None) -> Context:
    """Remember ``ctx`` in this process (the oldest beyond `_KEEP` is dropped)."""
    key = _cache_key(ctx.setup, model)
    _CONTEXTS[key] = ctx
    _CONTEXTS.move_to_end(key)
    while len(_CONTEXTS) > _KEEP:
        _CONTEXTS.popitem(last=False)
    return ctx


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
        run = ctx.setup.run
        ident = {**dataset_identity(ctx.dataset, run.data, run.split, run.split_file, progress),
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


def _check_device(run: RunOptions) -> None:
    if run.device.startswith("cuda") and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA device is available (torch.cuda.is_available() is False)")


def open_context(setup: RunSetup, model: Any = None, progress: bool = False) -> Context:
    """A worker's door: the run's shared parts from what the plan resolved
    (``model``: the run's adapter object, local executor only), built once per
    process. Never trains, never resolves a name into weights (open_model)."""
    key = _cache_key(setup, model)
    if key in _CONTEXTS:
        _CONTEXTS.move_to_end(key)
        return _fresh(_CONTEXTS[key], model, progress)
    _check_device(setup.run)
    return keep(build_context(setup, open_model(setup, model), setup.weights_from, progress), model)


def planned_context(setup: RunSetup, model: Any = None, progress: bool = False) -> Context:
    """Planning's door: resolve the run's weights (a missing demo checkpoint is
    trained here, once; weights.resolve_model), open the data, compute the
    card identity. The returned context's setup records what was resolved."""
    from ..data.spec import parse_spec

    run = setup.run
    _check_device(run)
    adapter, weights = resolve_model(model if model is not None else run.model, run.checkpoint,
                                     parse_spec(run.data)[0], run.device, progress, run.random_weights, run.seed,
                                     run.weights)
    # the jobs carry the resolved weights: a real path, and where it came from (a release by its name: each
    # machine fetches it into its own cache)
    path = None if weights == Weights.RELEASE else getattr(adapter, "checkpoint_path", None)
    return build_context(setup.resolved(path, weights), adapter, weights, progress)


def open_model(setup: RunSetup, model=None) -> ModelAdapter:
    """The adapter the plan resolved (``model``: the run's adapter object, on
    the local executor only): the checkpoint path, release or seed that
    `setup` records, loaded as it is. Never trains and never turns a name into
    weights; an unplanned setup or a checkpoint missing here is an InputError."""
    from ..registry import create_model

    run, origin = setup.run, setup.weights_from
    if model is not None:
        return with_checkpoint_digest(as_adapter(model), run.checkpoint).to(run.device).eval()
    if origin is None or run.checkpoint == DEMO_CHECKPOINT:
        raise InputError(f"run of {run.model} was not planned (no resolved weights): a worker opens what plan() "
                         "resolved and never trains: plan the run where it is (harness/plan.py)")
    if origin in (Weights.DEMO, Weights.CHECKPOINT) and not Path(run.checkpoint).exists():
        raise InputError(f"the checkpoint the plan resolved for {run.model} ({run.checkpoint}) is not on this "
                         "machine, and a worker never trains: share $RBSFM_CACHE with the workers, or pass "
                         "--checkpoint PATH to a file every machine has")
    if origin == Weights.RELEASE:  # by its name: each machine fetches it into its own cache, verified
        adapter = create_model(run.model, weights=run.weights, progress=False)
    elif origin == Weights.RANDOM:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(run.seed))
            adapter = create_model(run.model, checkpoint=None)
    else:
        adapter = create_model(run.model, checkpoint=run.checkpoint)
    return with_checkpoint_digest(adapter, run.checkpoint).to(run.device).eval()


def build_context(setup: RunSetup, adapter: ModelAdapter, weights: Weights, progress: bool) -> Context:
    """The data, protocol, trajectory and card identity of a run whose model is open."""
    from ..data.spec import open_dataset, parse_spec

    run = setup.run
    kind, _ = parse_spec(run.data)
    kw = {"size": tuple(adapter.input_size)} if kind == "synthetic" else {}
    if run.split_file:
        kw["split_file"] = run.split_file
    dataset = open_dataset(run.data, run.split, **kw)
    proto = protocol_of(dataset, run.protocol)
    n = len(dataset) if run.limit is None else min(int(run.limit), len(dataset))
    if n == 0:
        raise InputError(f"{run.data} split {run.split!r} has no samples")
    trajectory = None
    if has_trajectories(dataset, n) and "pose" in adapter.capabilities:
        trajectory = run.alignment or "scale"
    elif run.alignment is not None:
        why = "the model has no pose" if "pose" not in adapter.capabilities else (
            f"{run.data} split {run.split!r} has no consecutive frames with GT poses "
            "(try --split odom on synthetic)")
        raise InputError(f"--alignment {run.alignment}: pose metrics need a trajectory, but {why}")
    model_card = model_identity(adapter, weights)
    mt_depth = adapter.config().get("depth", {}).get("type") == "mt"
    ident = dataset_identity(dataset, run.data, run.split, run.split_file, progress)
    if n < len(dataset):  # a limited run measures other images than the whole split: part of the identity
        ident["images"] = f"first{n}"
    return Context(setup, adapter, weights, dataset, proto, list(range(n)), trajectory, ident, model_card,
                   LossConfig(upsample="nearest" if mt_depth else "bilinear"))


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
    ident.update(name=key, key=key, kind=kind)  # the card's dataset: its name is the key, its kind the spec's
    return ident
