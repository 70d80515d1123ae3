"""The perturbations learned before their pass (docs/PROTOCOLS.md §8.8, §8.9, §8.11): which they are, how each is
learned, what the pass carries of it and where the card records it. harness/plan.py names their learning split;
harness/job.py learns (or reads) each one's tensor (measure/learning.py) and hands it to the pass in a locator."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..suites import Perturbation
from . import patch, patch3d, uap


@dataclass(frozen=True)
class Learned:
    locator: str  # the Perturbation locator the pass reads it from, and the card's attack record
    kind: str  # the suite, and the learned file's suffix (<card>.<kind>.npz)
    applies: Callable[[Perturbation], bool]
    learn: Callable[..., tuple[torch.Tensor, dict]]
    carried: Callable[[torch.Tensor], torch.Tensor]  # what the pass applies of the learned tensor


LEARNED = (Learned("universal", "uap", uap.is_universal, uap.learn, lambda t: t),
           Learned("patch", "patch", patch.is_patch, patch.learn, patch.printed),
           Learned("scene_patch", "patch3d", patch3d.is_scene_patch, patch3d.learn, patch.printed))


def learned_of(p: Perturbation) -> Learned | None:
    return next((entry for entry in LEARNED if entry.applies(p)), None)
