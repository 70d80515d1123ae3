"""Effect checks of attack cards: judge an attack by what it does to the
prediction, not by its own loss (docs/PROTOCOLS.md §8.6).

Per card, over all its images:
- `attack_effect`: depth RMSE to GT under attack vs clean on the same images
  (ratio > 1: the attack hurt), and how far the prediction moved (RMSE
  between attacked and clean depth, network resolution);
- `beats_uniform_noise`: the attack does more than uniform noise of the same
  eps (untargeted: higher GT RMSE; flips: closer to the target);
- `loss_rose` (paper's pgd): the appearance loss went up; when it did but the
  depth error did not, the card says so (`loss_rose_depth_did_not`): the
  self-supervised loss is a proxy, and that is a finding about the model;
- `reaches_target` (flips): RMSE to the mirrored clean prediction fell.
A failed check names itself in the card's `flags` (cards.failed_checks).
Across a model's cards of one attack, `monotone_in_eps` (the error does not
fall as eps grows) is judged where it is shown, from the cards of every eps
present (reporting/monotone.py), never written onto a card.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..suites import WORST_CASE_NAMES

TARGETED = ("flip_h", "flip_v")


def _mean(xs) -> float | None:
    xs = [float(x) for x in xs if x is not None and np.isfinite(x)]
    return float(np.mean(xs)) if xs else None


@dataclass
class EffectTally:
    """Per-image values collected batch by batch for one attack card."""

    rmse_clean: list = field(default_factory=list)
    rmse_attacked: list = field(default_factory=list)
    rmse_noise: list = field(default_factory=list)
    prediction_change: list = field(default_factory=list)
    loss_clean: list = field(default_factory=list)
    loss_attacked: list = field(default_factory=list)
    loss_noise: list = field(default_factory=list)

    def checks(self, name: str) -> dict:
        clean, adv, noise = _mean(self.rmse_clean), _mean(self.rmse_attacked), _mean(self.rmse_noise)
        out = {}
        effect = {"rmse_clean": clean, "rmse_attacked": adv, "ratio": None,
                  "prediction_change_rmse": _mean(self.prediction_change), "ok": None}
        if clean and adv is not None:
            effect["ratio"] = adv / clean
            effect["ok"] = adv > clean
        else:
            effect["reason"] = "no GT depth: only the prediction change is measured"
        out["attack_effect"] = effect
        l_clean, l_adv, l_noise = _mean(self.loss_clean), _mean(self.loss_attacked), _mean(self.loss_noise)
        if name in TARGETED:
            out["reaches_target"] = {"target_rmse_before": l_clean, "target_rmse_after": l_adv,
                                     "ok": l_adv is not None and l_clean is not None and l_adv < l_clean}
            out["beats_uniform_noise"] = {"target_rmse_noise": l_noise, "target_rmse_attacked": l_adv,
                                          "ok": l_adv is not None and l_noise is not None and l_adv <= l_noise}
        else:
            out["beats_uniform_noise"] = {"rmse_noise": noise, "rmse_attacked": adv,
                                          "ok": None if noise is None or adv is None else adv >= noise}
            # an appearance-loss attack: did its loss rise, and the error?
            if name not in ("pgd_gt", "apgd_gt", *WORST_CASE_NAMES):
                rose = l_adv is not None and l_clean is not None and l_adv > l_clean
                out["loss_rose"] = {"loss_clean": l_clean, "loss_attacked": l_adv, "ok": rose}
                if rose and effect["ok"] is False:
                    out["loss_rose_depth_did_not"] = {
                        "ok": False, "finding": "the appearance loss rose but the depth error against GT did not: "
                                                "its self-supervised loss is a poor proxy for this model's error"}
        return out
