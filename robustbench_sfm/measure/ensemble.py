"""An ensemble of other models to learn a perturbation on, for a black-box transfer (`--transfer-from A+B`,
docs/PROTOCOLS.md §8.10): the model under test never sees the perturbation while it is learned.

The ensemble's depth is the geometric mean of its members' depths, each member reading the input at its own input
size (bilinear resize, as the learned perturbation is differentiable through it) and its depth brought back to the
input's size: the log-depth objectives of the patches then ascend the mean of the members' own objectives, whatever
each member's depth scale. Members are single-frame (a multi-frame member would need frames the learner does not
draw for it).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from ..adapter import ModelAdapter
from ..errors import InputError

SEPARATOR = "+"


def members_of(source: str) -> list[str] | None:
    """The members of an ensemble source (``a+b``), None for a single model."""
    names = [n.strip() for n in source.split(SEPARATOR)]
    if len(names) == 1:
        return None
    if any(not n for n in names) or len(set(names)) != len(names):
        raise InputError(f"--transfer-from {source}: an ensemble is distinct model names joined by "
                         f"{SEPARATOR!r} (e.g. tc{SEPARATOR}tt_deit)")
    return names


class EnsembleAdapter(ModelAdapter):
    """One adapter whose depth is the members' geometric mean, read at ``input_size`` (a class, not a closure: a
    job carrying it to a worker process pickles it)."""

    def __init__(self, members: list, input_size: tuple[int, int]):
        for m in members:
            if getattr(m, "depth_context", ()):
                raise InputError(f"--transfer-from: {m.name} reads several frames; an ensemble's members read one")
        self.members, self.input_size = list(members), tuple(input_size)
        self.name = SEPARATOR.join(m.name for m in members)

    def depth(self, images: torch.Tensor) -> torch.Tensor:
        size = tuple(images.shape[-2:])
        logs = []
        for m in self.members:
            x = images if tuple(m.input_size) == size else F.interpolate(images, size=tuple(m.input_size),
                                                                         mode="bilinear", align_corners=False)
            d = m.depth(x.to(m.device))
            if tuple(d.shape[-2:]) != size:
                d = F.interpolate(d, size=size, mode="bilinear", align_corners=False)
            logs.append(torch.log(d.clamp(min=1e-3)).to(images.device))
        return torch.exp(torch.stack(logs).mean(0))

    def modules(self) -> list:
        return [mod for m in self.members for mod in m.modules()]


def ensemble_adapter(members: list, input_size: tuple[int, int]) -> EnsembleAdapter:
    return EnsembleAdapter(members, input_size)
