"""Robust training: what a `CorruptionAugment` or `AdversarialTraining`
recipe (training/recipes.py) does to one training step's network inputs.

Both change only what the networks *read*. The photometric loss keeps
comparing the clean frames, as the benchmark's own attack does
(measure/attack_losses.py) and as Monodepth2 keeps its colour-jittered
network inputs apart from the loss's frames; a corrupted loss target would
teach the model to reproduce the corruption, not to see through it.
Every draw comes from the step's generator, so a run stays deterministic.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

import corruptions

from .recipes import AdversarialTraining, CorruptionAugment


def numpy_rng(generator: torch.Generator) -> np.random.Generator:
    """A numpy generator drawn from the step's torch generator (the corruptions take numpy's)."""
    return np.random.default_rng(int(torch.randint(0, 2**62, (1,), generator=generator)))


def _to_uint8(img: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray((img.detach().permute(1, 2, 0).cpu().numpy() * 255.0).round().clip(0, 255)
                                .astype(np.uint8))


def _to_float(arr: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(arr)).permute(2, 0, 1).to(like) / 255.0


def _chain(img: np.ndarray, steps: list[tuple[str, int]], rng: np.random.Generator) -> np.ndarray:
    for name, severity in steps:
        img = corruptions.corrupt(img, name, severity, rng=rng)
    return img


def corrupt_inputs(frames: list[torch.Tensor], augment: CorruptionAugment,
                   rng: np.random.Generator) -> list[torch.Tensor]:
    """``frames`` (target first, then the neighbours; each Bx3xHxW in [0, 1])
    with each sample corrupted with probability ``augment.p``: one corruption
    and severity for all of its frames, each frame with noise of its own."""
    out = [f.clone() for f in frames]
    lo, hi = augment.severities
    names = list(augment.names)
    for b in range(frames[0].shape[0]):
        if rng.random() >= augment.p:
            continue
        if augment.augmix:
            weights = rng.dirichlet(np.ones(augment.width))
            keep = rng.beta(1.0, 1.0)
            chains = [[(names[rng.integers(len(names))], int(rng.integers(lo, hi + 1)))
                       for _ in range(int(rng.integers(1, 4)))] for _ in range(augment.width)]
        else:
            step = (names[rng.integers(len(names))], int(rng.integers(lo, hi + 1)))
        for f, frame in enumerate(frames):
            img = _to_uint8(frame[b])
            if augment.augmix:
                mix = sum(w * _chain(img, c, rng).astype(np.float64) for w, c in zip(weights, chains, strict=True))
                mixed = keep * img.astype(np.float64) + (1.0 - keep) * mix
                out[f][b] = _to_float(mixed.round().clip(0, 255).astype(np.uint8), frame)
            else:
                out[f][b] = _to_float(_chain(img, [step], rng), frame)
    return out


def adversarial_input(x: torch.Tensor, loss_fn: Callable[[torch.Tensor], torch.Tensor],
                      adversarial: AdversarialTraining, generator: torch.Generator) -> torch.Tensor:
    """PGD within the L-inf ball of ``adversarial.eps`` / 255 around ``x``,
    ascending ``loss_fn`` (per-sample losses), from a uniform random start;
    gradients reach ``x`` only (the networks' parameters collect none)."""
    eps = adversarial.eps / 255.0
    alpha = 2.5 * eps / adversarial.steps
    delta = (torch.rand(x.shape, generator=generator) * 2 - 1).to(x) * eps
    adv = (x + delta).clamp(0, 1).detach()
    for _ in range(adversarial.steps):
        adv.requires_grad_(True)
        (grad,) = torch.autograd.grad(loss_fn(adv).sum(), adv)
        adv = torch.min(torch.max(adv.detach() + alpha * grad.sign(), x - eps), x + eps).clamp(0, 1)
    return adv.detach()
