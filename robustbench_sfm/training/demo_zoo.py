"""Demo checkpoints for the bundled models on the embedded synthetic world.

`rbsfm run` on `synthetic` without --checkpoint uses the cached demo
checkpoint of the model, training it first (saying so) if it is missing. The
cache key covers everything that changes the result: the model's demo
config, the synthetic dataset's version, the demo recipe and the seed.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
import os
import sys
from pathlib import Path

from filelock import FileLock

from ..cache import cache_dir
from ..data import world
from ..data.synthetic import SyntheticConfig
from .recipes import RECIPE_VERSION, recipe_for

SECONDS_PER_STEP = 0.5  # measured here (2 CPU cores, 96x320, batch 4): 0.33-0.65 by model and host load


def _demo_recipe(name: str):
    from ..models.zoo import zoo_config

    config = zoo_config(name, "demo")
    return config, recipe_for(config, "demo")


def demo_key(name: str, seed: int = 0) -> str:
    config, recipe = _demo_recipe(name)
    payload = {"config": config, "synthetic": f"v{world.GENERATOR_VERSION}-{SyntheticConfig().key()}",
               "recipe": RECIPE_VERSION, "recipe_fields": json.dumps(asdict(recipe), sort_keys=True, default=str),
               "seed": int(seed)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def demo_path(name: str, seed: int = 0) -> Path:
    return cache_dir("zoo") / f"{name}-demo-{demo_key(name, seed)}.safetensors"


def demo_checkpoint(name: str, *, seed: int = 0, progress: bool = True) -> Path:
    """The cached demo checkpoint of a zoo model, trained now if missing."""
    from ..registry import get_spec
    from .trainer import train

    name = get_spec(name).name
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
