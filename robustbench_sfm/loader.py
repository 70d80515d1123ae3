"""The one model loader: a model and its weights -> the adapter and a provenance record.

Two steps, one module. `resolve_weights` (planning only) decides where the weights come from:
a file the user named, a release by name, the demo checkpoint (trained here, once, if missing),
random weights from the seed, or a plugin's own; it may train or fetch. `open_model` (planning
and every worker) loads exactly what was resolved and never trains or resolves. `load_model` is
the two in one, for the model under test, a depth-aware corruption's reference model and the API.

The `Provenance` is where the weights came from (origin, the file and its sha256, the release);
it goes onto the card's `model` part beside the identity (`model_identity`: the digest of the
tensors that compute the numbers, whatever the origin). Nothing is attached to the adapter.

Words: *weights* are the tensors (`weights_sha256` digests them; `--weights NAME` picks a
release of them); their *origin* is the `Origin` vocabulary (a card's `model.weights`, the name
cards have always used for it); this module is the *loader*.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import InputError
from .vocabulary import Origin

DEMO_CHECKPOINT = "demo"  # --checkpoint demo: the synthetic-trained demo checkpoint, on any data


@dataclass(frozen=True)
class Resolved:
    """Where a model's weights come from, as planning resolved it: enough for any machine to open the
    same weights (``checkpoint`` a real path, never 'demo'; ``release`` a name each machine fetches into
    its own cache, verified; ``seed`` draws random weights)."""

    origin: Origin
    checkpoint: str | None = None
    release: str | None = None
    seed: int = 0


@dataclass(frozen=True)
class Provenance:
    """Where the weights of an open model came from (the card's provenance, never its identity)."""

    origin: Origin
    path: str | None = None  # the file or release folder read on this machine
    file_sha256: str | None = None  # its sha256 (a folder: of its files)
    release: dict | None = None  # models/releases.py: name, url, digests, how it was verified
    meta: dict | None = None  # what its registry entry (or the adapter) says of the model: paper, venue, ...
    code_sha256: str | None = None  # a plugin loaded from a file or module: the digest of its source (identity)

    def card(self) -> dict:
        """The provenance fields of a card's `model` part (a path as `portable_path` names it)."""
        return {"weights": self.origin, "checkpoint_sha256": self.file_sha256,
                **({"code_sha256": self.code_sha256} if self.code_sha256 else {}),
                "checkpoint": None if self.path is None else portable_path(self.path),
                **({"release": dict(self.release)} if self.release else {}),
                **({"meta": dict(self.meta)} if self.meta else {})}


def uses_demo_checkpoint(spec, checkpoint: str | None, data_kind: str, random_weights: bool) -> bool:
    """Whether a model (its registry spec) runs on its demo checkpoint: when asked for by name, or by
    default for a model with demo weights on synthetic data."""
    return checkpoint == DEMO_CHECKPOINT or (checkpoint is None and spec.demo_weights
                                             and data_kind == "synthetic" and not random_weights)


def resolve_weights(model: Any, checkpoint: str | None = None, *, release: str | None = None,
                    random_weights: bool = False, seed: int = 0, data_kind: str = "synthetic",
                    train: bool = True, progress: bool = True) -> Resolved:
    """Planning's step: where the weights of ``model`` (a registered name or an adapter object) come from.

    A model with demo weights on real data needs its weights named: without them its numbers would
    come from random initialisation, so that is an input error. A demo checkpoint missing from the
    cache is trained here, once (``train``; else refused)."""
    if release is not None:
        if not isinstance(model, str):
            raise InputError(f"--weights {release}: release weights load into a registered model by name, "
                             "not into an adapter object")
        if random_weights:
            raise InputError("--random-weights and --weights exclude each other")
        if checkpoint is not None:
            raise InputError(f"--weights {release} and --checkpoint {checkpoint} exclude each other")
        return Resolved(Origin.RELEASE, release=release)
    if not isinstance(model, str):
        return Resolved(Origin.CHECKPOINT if checkpoint is not None else Origin.PLUGIN, checkpoint)
    from .registry import get_spec

    spec = get_spec(model)
    if random_weights and checkpoint is not None:
        raise InputError("--random-weights and --checkpoint exclude each other")
    if uses_demo_checkpoint(spec, checkpoint, data_kind, random_weights):
        if not spec.demo_weights:
            raise InputError(f"--checkpoint demo: {spec.name} is not a bundled model, it has no demo checkpoint")
        from .training.demo_zoo import demo_checkpoint

        return Resolved(Origin.DEMO, str(demo_checkpoint(spec.name, progress=progress, train=train)))
    if checkpoint is not None:
        return Resolved(Origin.CHECKPOINT, checkpoint)
    if spec.weights_required and not random_weights:
        raise InputError(f"{spec.name} has no weights of its own: name them with --weights NAME (its releases: "
                         "`rbsfm weights`) or --checkpoint DIR (a folder of its authors' files), or pass "
                         "--random-weights for a smoke test")
    if not spec.demo_weights and not spec.weights_required:
        return Resolved(Origin.PLUGIN)
    if not random_weights:
        raise InputError(
            f"{spec.name} is a bundled model and no --checkpoint was given: on {data_kind} data its weights "
            f"would be random. Pass --checkpoint PATH (a release or your own training), --checkpoint demo "
            f"(the checkpoint trained on the synthetic world), or --random-weights for a smoke test")
    return Resolved(Origin.RANDOM, seed=int(seed))


def open_model(model: Any, resolved: Resolved, device: str = "cpu", *, progress: bool = False):
    """(adapter, Provenance) of what ``resolved`` records, loaded as it is, on ``device``, in eval mode.
    Never trains and never turns a name into weights: a checkpoint missing on this machine is an
    InputError (a release is fetched into this machine's cache, verified)."""
    import torch

    from .adapter import as_adapter
    from .registry import create_model, get_spec, release_checkpoint

    origin, path, release = resolved.origin, resolved.checkpoint, None
    if path == DEMO_CHECKPOINT:
        raise InputError(f"weights of {model} were not resolved ('demo' is a name, not a file): plan the run "
                         "where it is (harness/plan.py); a worker opens what planning resolved and never trains")
    if origin in (Origin.DEMO, Origin.CHECKPOINT) and path is not None and not Path(path).exists():
        raise InputError(f"the checkpoint resolved for {getattr(model, 'name', model)} ({path}) is not on this "
                         "machine, and a worker never trains: share $RBSFM_CACHE with the workers, or pass "
                         "--checkpoint PATH to a file every machine has")
    meta = code = None
    if not isinstance(model, str):
        adapter = as_adapter(model)
    else:
        spec = get_spec(model)
        meta = dict(spec.meta) or None
        code = source_digest(spec.module) if spec.module else None
        if origin == Origin.RELEASE:
            path, release = release_checkpoint(spec, resolved.release, progress)
        if origin == Origin.RANDOM:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(resolved.seed))
                adapter = create_model(model, checkpoint=None)
        else:
            adapter = create_model(model, checkpoint=path)
    adapter = adapter.to(device).eval()
    own_meta = getattr(adapter, "meta", None)
    provenance = Provenance(origin, None if path is None else str(path), file_digest(adapter, path), release,
                            dict(own_meta) if own_meta else meta, code)
    return adapter, provenance


def source_digest(module_name: str) -> str:
    """The digest of a plugin's source: its module's file, or every .py file of its package (relative
    paths, sizes, bytes: digests.files_sha256): a changed forward pass is another model."""
    import importlib
    import sys

    from .digests import files_sha256

    module = sys.modules.get(module_name) or importlib.import_module(module_name)
    file = Path(getattr(module, "__file__", "") or "")
    if not file.is_file():
        raise InputError(f"plugin module {module_name} has no source file to identify it by")
    if file.name == "__init__.py":
        return files_sha256(file.parent, sorted(file.parent.rglob("*.py")))
    return files_sha256(file.parent, [file])


def load_model(model: Any, checkpoint: str | None = None, *, weights: str | None = None,
               random_weights: bool = False, seed: int = 0, data_kind: str = "synthetic", device: str = "cpu",
               train: bool = True, progress: bool = True):
    """`resolve_weights` then `open_model`: (adapter, Provenance). ``weights``: a release name."""
    resolved = resolve_weights(model, checkpoint, release=weights, random_weights=random_weights, seed=seed,
                               data_kind=data_kind, train=train, progress=progress)
    return open_model(model, resolved, device, progress=progress)


def file_digest(adapter, path: str | None) -> str | None:
    """The sha256 of the file (or release folder) the weights were read from: the one the model computed
    as it loaded that file (models/sfm.py does), else read here."""
    if path is None:
        return None
    declared = getattr(adapter, "checkpoint_sha256", None)
    if declared is not None and getattr(adapter, "checkpoint_path", None) == str(path):
        return declared
    from .files import file_sha256, paths_sha256

    p = Path(path)
    return paths_sha256(sorted(p.iterdir())) if p.is_dir() else file_sha256(p)


def model_identity(adapter, provenance: Provenance) -> dict:
    """The card's `model` part: the digest of the tensors that compute the numbers
    (digests.weights_sha256, after loading, whatever the origin) is the identity; the
    provenance record says where they came from."""
    from .digests import weights_sha256

    # rbsfm's own networks build their config from the checkpoint they load and check the tensors against it;
    # any other adapter declares sizes and config its tensors do not pin: those are identity too
    pinned = getattr(adapter, "config_from_tensors", False)
    digest, how = weights_sha256(adapter.modules(), getattr(adapter, "fingerprint", None),
                                 config=None if pinned else adapter.config(), code=provenance.code_sha256)
    return {"name": adapter.name, "weights_sha256": digest, "identity": how, **provenance.card(),
            "config": adapter.config(), "capabilities": sorted(adapter.capabilities)}


def portable_path(path: str) -> str:
    """A path as a card names it: shipped package data as `package:<path in the package>` and the user
    cache as `cache:<path in it>`, so a committed card holds no folder of the machine that measured it;
    a user's own path as given."""
    from .cache import cache_dir

    p = Path(path).resolve()
    package = Path(__file__).resolve().parent
    for prefix, root in (("package:" + package.name + "/", package), ("cache:", cache_dir().resolve())):
        try:
            return prefix + p.relative_to(root).as_posix()
        except ValueError:
            continue
    return str(path)
