"""Demo checkpoints for the bundled models on the embedded synthetic world.

Two sources, one answer to "which weights does `--checkpoint demo` mean":

- **shipped** (`SHIPPED`): the demo weights that the README's main job, the
  CI gate (`.ci/gate`) and the committed demo leaderboard use are package
  data (`demo_weights/<name>.safetensors`, sha256 pinned here): float32,
  byte for byte what `rbsfm train --model NAME` wrote on the machine that
  trained them (so a retrain there reproduces the file exactly).
  Training is deterministic on one machine but a transformer's is not
  bit-identical across CPUs, so numbers that must agree on every machine
  come from fixed weights, never from a checkpoint trained where they run;
- **cached**: every other bundled model is trained on first use (saying so)
  and cached in `$RBSFM_CACHE/zoo`, keyed by everything that changes the
  result: the model's demo config, the synthetic dataset's version, the
  demo recipe and the seed.

A shipped file is used only while its recorded demo key equals the current
one: a recipe or data change makes it stale (a test says so, naming the
command that re-ships it) and the model falls back to the cache path.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock

from ..cache import cache_dir
from ..data import world
from ..data.synthetic import SyntheticConfig
from ..errors import InputError
from .recipes import RECIPE_VERSION, recipe_for

SECONDS_PER_STEP = 0.5  # measured here (2 CPU cores, 96x320, batch 4): 0.33-0.65 by model and host load
SHIPPED_DIR = Path(__file__).with_name("demo_weights")


@dataclass(frozen=True)
class ShippedWeights:
    """One shipped demo checkpoint: the demo key it was trained under and the sha256 of the file."""

    demo_key: str
    sha256: str

    def path(self, name: str) -> Path:
        return SHIPPED_DIR / f"{name}.safetensors"


# The five models of the demo leaderboard (reports/make_demo.sh); monodepth2
# and tt_deit are also the gate's and the README main job's; and the three
# trained models with known answers (models/zoo.py KNOWN_ANSWERS), which the
# committed demo's validity table compares with monodepth2 (a fresh machine
# would otherwise train each for minutes before its first card; the fourth,
# monodepth2_prefilter, uses monodepth2's file). float32 as trained
# (98 MB of the 100 MB budget): float16 would halve that, but every
# card key and number would move and a retrain could no longer be checked
# byte for byte. Regenerate with `python tools/ship_demo_weights.py NAME...`
# (trains on this machine if needed, copies, prints the rows).
SHIPPED: dict[str, ShippedWeights] = {
    "monodepth2": ShippedWeights("7cb4d6175bac7dc2",
                                 "7d4f66e6c611b3fa5650e9da5a0c111921453f55c1d703f90442cd98dd499309"),
    "tc": ShippedWeights("0a7626f77ed2363b", "50d39c4c0ede53522163b7a96a560b7a130468cb6dbacdfee9e6f573b2f3afec"),
    "ct": ShippedWeights("c68880a5854324d6", "0d1152e1be94e1cb7f88d11e2556e1f4ad7b5347a2e04f5074d3002508f40f96"),
    "tt_deit": ShippedWeights("ea8ba6dfd7a698fb", "497f3c51a8d42c96d911195e54b839225755a141a9bbf5d4a993652a367bc0e3"),
    "tt_pvt": ShippedWeights("e4b4f60bb47f7d52", "f8b04f990c0850956abba0c6ad977426bb23f01897012713b40a73c7fcf26f95"),
    "monodepth2_noise_aug": ShippedWeights("029181ba1ab86d38",
                                           "6b21153ab74c0534e9d1d3ec30dfe445bee9f41f02e3c5a7f7c5e07e670ee2a7"),
    "monodepth2_blur_aug": ShippedWeights("8fd13e15c65965cb",
                                          "0fcc530d9f9bdf18eac58caf4f78794923f40276de4a35d75935b3072dcc44ba"),
    "monodepth2_adv4": ShippedWeights("644a45e20726d11f",
                                      "86e6779fe9ddbf061c73e54c91597e3380b1c6215f54ceca079a3ef8d45fd5c1"),
}

# The machine the shipped files were trained on, as `machine_fingerprint()`
# says it: on a machine that says the same, retraining gives the same bytes.
SHIPPED_ON = "torch 2.13.0+cpu x86_64 AVX512 cpu-flags fc7df03f53a7"

_verified: set[str] = set()


def machine_fingerprint() -> str:
    """What decides whether training here is bit-identical to training there:
    the torch build, the architecture, the instruction set torch dispatches
    to, and the CPU's feature flags."""
    import platform

    import torch

    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                flags = " ".join(sorted(line.split(":", 1)[1].split()))
                break
    except OSError:
        pass
    return (f"torch {torch.__version__} {platform.machine()} {torch.backends.cpu.get_cpu_capability()} "
            f"cpu-flags {hashlib.sha256(flags.encode()).hexdigest()[:12]}")


def trained_here() -> bool:
    """Whether this machine is like the one that trained the shipped files."""
    return machine_fingerprint() == SHIPPED_ON


def _demo_recipe(name: str):
    from ..models.zoo import zoo_config

    config = zoo_config(name, "demo")
    return config, recipe_for(config, "demo")


def demo_key(name: str, seed: int = 0) -> str:
    config, recipe = _demo_recipe(name)
    payload = {"config": config, "synthetic": f"v{world.GENERATOR_VERSION}-{SyntheticConfig().key()}",
               "recipe": RECIPE_VERSION,
               "recipe_fields": json.dumps(recipe.fields_for_key(), sort_keys=True, default=str),
               "seed": int(seed)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def demo_path(name: str, seed: int = 0) -> Path:
    """Where the cache keeps (or `rbsfm train` writes) a trained demo checkpoint."""
    return cache_dir("zoo") / f"{name}-demo-{demo_key(name, seed)}.safetensors"


def shipped_weights(name: str, seed: int = 0) -> ShippedWeights | None:
    """The shipped entry of a model if it is current for (name, seed), else None."""
    entry = SHIPPED.get(name)
    return entry if entry is not None and entry.demo_key == demo_key(name, seed) else None


def _verified_path(name: str, entry: ShippedWeights) -> Path:
    """The shipped file, its sha256 checked once per process."""
    from ..files import file_sha256

    path = entry.path(name)
    if name not in _verified:
        if not path.is_file():
            raise InputError(f"the shipped demo weights of {name} are missing ({path}); reinstall robustbench-sfm")
        sha = file_sha256(path)
        if sha != entry.sha256:
            raise InputError(f"the shipped demo weights {path} are damaged (sha256 {sha[:16]}..., expected "
                             f"{entry.sha256[:16]}...); reinstall robustbench-sfm")
        _verified.add(name)
    return path


def weights_of(name: str) -> str:
    """Whose demo weights a model uses: its own, or (a constructed known answer,
    models/zoo.py WEIGHTS_OF) the model it is built around."""
    from ..models.zoo import WEIGHTS_OF

    return WEIGHTS_OF.get(name, name)


def demo_available(name: str, seed: int = 0) -> bool:
    """Whether `demo_checkpoint` would return without training."""
    name = weights_of(name)
    return shipped_weights(name, seed) is not None or demo_path(name, seed).exists()


def demo_checkpoint(name: str, *, seed: int = 0, progress: bool = True, train: bool = True) -> Path:
    """The demo checkpoint of a zoo model: the shipped file, else the cached
    one, trained now if missing — unless ``train`` is False (a worker: only
    the planner trains, before any job is handed out), then a missing one is
    an InputError that says what to do."""
    from ..registry import get_spec

    name = weights_of(get_spec(name).name)
    entry = shipped_weights(name, seed)
    if entry is not None:
        return _verified_path(name, entry)
    if not train and not demo_path(name, seed).exists():
        raise InputError(f"the demo checkpoint of {name} is not in this machine's cache ({demo_path(name, seed)}), "
                         "and a worker never trains: plan the run where it is (planning trains it once), share "
                         "$RBSFM_CACHE with the workers, or pass --checkpoint PATH")
    return trained_demo_checkpoint(name, seed=seed, progress=progress)


def trained_demo_checkpoint(name: str, *, seed: int = 0, progress: bool = True) -> Path:
    """The demo checkpoint trained on this machine (cached; trained now if
    missing), whether or not the model also has shipped weights."""
    from .trainer import train

    path = demo_path(name, seed)
    if path.exists():
        return path
    # several runs (processes, Ray workers) may need the same checkpoint at
    # once: one trains it, the others wait on the lock and then find it
    with FileLock(str(path.with_name(path.name + ".lock"))):
        if path.exists():
            return path
        steps = _demo_recipe(name)[1].steps
        minutes = steps * SECONDS_PER_STEP / 60
        print(f"rbsfm: no demo checkpoint for {name} yet; training it on the synthetic world first "
              f"({steps} steps, about {minutes:.0f} minutes on 2 CPU cores; cached at {path})",
              file=sys.stderr, flush=True)
        tmp = path.with_name(f".{path.stem}.{os.getpid()}.safetensors")
        train(name, preset="demo", out=str(tmp), seed=seed, progress=progress)
        os.replace(tmp, path)
        state = tmp.with_name(tmp.name + ".train.pt")
        if state.exists():
            os.replace(state, path.with_name(path.name + ".train.pt"))
    return path
