"""What a pass measured for one card (`Measurement`): the outcomes a card carries, typed.

passes.py fills it; harness/job.py turns it into a card (`card_parts` are exactly the
outcome fields of cards.Card, so nothing is whitelisted by name in two places).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Measurement:
    metrics: dict  # metric -> mean over the images (metrics/table.py)
    n_images: int  # the images the depth metrics average over
    seconds: float = 0.0  # the card's own work plus its share of the pass's loading
    stages: dict = field(default_factory=dict)  # seconds per stage (load, corrupt, predict, score, attack, ...)
    shared_pass: dict | None = None  # the pass it shared: wall seconds, cards, workers (a card's timings.pass)
    preview: dict = field(default_factory=dict)  # arrays saved beside the card (inputs, disparities, trajectory)
    # the outcome parts of a card (cards.Card), where measured:
    attack: dict | None = None
    checks: dict | None = None
    flags: list | None = None
    pose: dict | None = None
    efficiency: dict | None = None
    per_image: dict | None = None
    per_segment: dict | None = None

    OUTCOMES = ("attack", "checks", "flags", "pose", "efficiency", "per_image", "per_segment")

    def card_parts(self) -> dict:
        """The card's outcome fields that were measured."""
        return {k: getattr(self, k) for k in self.OUTCOMES if getattr(self, k) is not None}
