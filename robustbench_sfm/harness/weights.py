"""Where a run's weights come from, and what identifies them.

Planning *resolves* (`resolve_model`: a name, a release, the demo
checkpoint, trained here once if missing, or random weights from the seed)
and records the outcome in the jobs' `RunSetup`: a real path and its origin.
A worker opens exactly that (context.open_model), and never trains or resolves.
`model_identity` is the card's `model` part: the digest of the tensors that
compute the numbers, whatever the origin.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..adapter import ModelAdapter, as_adapter
from ..errors import InputError
from ..vocabulary import Weights

DEMO_CHECKPOINT = "demo"  # --checkpoint demo: the synthetic-trained demo checkpoint, on any data


def uses_demo_checkpoint(spec, checkpoint: str | None, data_kind: str, random_weights: bool) -> bool:
    """Whether a model (its registry spec) runs on its demo checkpoint: when
    asked for by name, or by default for a bundled model on synthetic data."""
    return checkpoint == DEMO_CHECKPOINT or (checkpoint is None and spec.source == "bundled"
                                             and data_kind == "synthetic" and not random_weights)


def resolve_model(model, checkpoint: str | None, data_kind: str, device: str, progress: bool,
                  random_weights: bool = False, seed: int = 0, release: str | None = None
                  ) -> tuple[ModelAdapter, Weights]:
    """Planning's door: an adapter from a name or an object, and where its weights come from:
    'checkpoint' (a file the user named), 'release' (release weights by
    name, fetched into the cache: models/releases.py), 'demo' (the cached
    demo checkpoint: the default on synthetic, `--checkpoint demo`
    elsewhere), 'random' (a bundled model with --random-weights) or 'plugin'
    (a plugin's own).

    A bundled model on real data needs its weights named: without them its
    numbers would come from random initialisation, so that is an input error.
    Random weights are drawn from ``seed`` (the run's): the same seed, the same
    weights (and so the same weights digest), another seed, other weights.
    A demo checkpoint missing from the cache is trained here, once."""
    weights = Weights.CHECKPOINT
    if release is not None:
        if not isinstance(model, str):
            raise InputError(f"--weights {release}: release weights load into a registered model by name, "
                             "not into an adapter object")
        if random_weights:
            raise InputError("--random-weights and --weights exclude each other")
        if checkpoint is not None:
            raise InputError(f"--weights {release} and --checkpoint {checkpoint} exclude each other")
        from ..registry import create_model

        return create_model(model, weights=release, progress=progress).to(device).eval(), Weights.RELEASE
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

            checkpoint, weights = str(demo_checkpoint(spec.name, progress=progress, train=True)), Weights.DEMO
        elif checkpoint is None and bundled and not random_weights:
            raise InputError(
                f"{spec.name} is a bundled model and no --checkpoint was given: on {data_kind} data its weights "
                f"would be random. Pass --checkpoint PATH (a release or your own training), --checkpoint demo "
                f"(the checkpoint trained on the synthetic world), or --random-weights for a smoke test")
        elif checkpoint is None:
            weights = Weights.RANDOM if bundled else Weights.PLUGIN
        if weights == Weights.RANDOM:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(seed))
                adapter = create_model(model, checkpoint=None)
        else:
            adapter = create_model(model, checkpoint=checkpoint)
    else:
        adapter = as_adapter(model)
        weights = Weights.CHECKPOINT if checkpoint is not None else Weights.PLUGIN
    return with_checkpoint_digest(adapter, checkpoint).to(device).eval(), weights


def with_checkpoint_digest(adapter: ModelAdapter, checkpoint: str | None) -> ModelAdapter:
    """The adapter with the sha256 and path of the file (or release folder) its
    weights came from, as provenance (the identity is the tensors' digest)."""
    if checkpoint is not None and getattr(adapter, "checkpoint_sha256", None) is None:
        from ..files import file_sha256, paths_sha256

        p = Path(checkpoint)
        adapter.checkpoint_sha256 = paths_sha256(sorted(p.iterdir())) if p.is_dir() else file_sha256(p)
        adapter.checkpoint_path = str(p)
    return adapter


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
