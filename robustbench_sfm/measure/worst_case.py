"""The worst-case ensemble (suite `worst-case`; docs/PROTOCOLS.md §8.7): for
each image, the perturbation among several attacks that gives the largest
depth error, as RobustBench's AutoAttack keeps the worst case per example.

Components, each within the same L-inf ball:
- `pgd_gt`: the label-based PGD (Kurakin schedule, no random start), so the
  ensemble contains it and is never below it;
- `apgd_silog`: APGD on the scale-invariant log error to GT;
- `apgd_rmse`: APGD on the protocol's RMSE to GT (the reported number);
- `apgd_appearance`: APGD on the paper's appearance loss (needs neighbours);
- `square_rmse`: a gradient-free square search on the RMSE to GT, for models
  whose gradients are zero, masked or non-finite.
Every component's perturbation is scored with the card's protocol; each
image keeps the one with the largest RMSE to GT (ties: the first in the
order above). Budgets (iterations, restarts, queries) are fixed per suite
version and recorded on the card (APGD never runs fewer iterations than
Kurakin's schedule gives the paper's PGD at that eps); every random draw is seeded by the card's
seed and the batch's sample ids.
"""
from __future__ import annotations

import numpy as np
import torch

import attacks

from ..metrics import METRIC_NAMES
from .attack_losses import appearance_closure, gt_error_closure, gt_rmse_closure
from .depth import predict_depth, score_depth
from .inputs import batch_generator

COMPONENTS = ("pgd_gt", "apgd_silog", "apgd_rmse", "apgd_appearance", "square_rmse")
RMSE = METRIC_NAMES.index("rmse")


def select_worst(scores: dict[str, np.ndarray]) -> np.ndarray:
    """Per image, the index (in ``scores``' order) of the component with the
    largest error; ties go to the earlier one, NaN (no valid GT) never wins."""
    table = np.stack([np.nan_to_num(np.asarray(v, dtype=float), nan=-np.inf) for v in scores.values()], axis=1)
    return table.argmax(axis=1)


def ensemble(model, batch, eps: float, params: dict, device, loss_config, protocol, seed: int):
    """(adversarial batch, its depth prediction, record): per image the
    component with the largest RMSE to GT; the record has the winners, each
    component's per-image RMSE and losses, and forward / backward counts."""
    x = batch.images.to(device)
    silog = gt_error_closure(model, batch, device, protocol)
    rmse = gt_rmse_closure(model, batch, device, protocol)
    # never fewer APGD iterations than the paper's PGD takes at this eps (Kurakin: 20 at eps 16)
    its = max(int(params["apgd_iterations"]), attacks.kurakin_iterations(eps))
    restarts, queries = int(params["restarts"]), int(params["square_queries"])
    mods = model.modules()
    out: dict[str, torch.Tensor] = {}
    passes = {"forward": 0, "backward": 0}
    skipped = {}
    for name in params.get("components", COMPONENTS):
        gen = batch_generator(seed, batch, name, eps)
        if name == "pgd_gt":
            res = attacks.pgd(x, silog, eps, step=params.get("step", 1.0), models=mods)
            passes["forward"] += res.record.iterations
            passes["backward"] += res.record.iterations
        elif name.startswith("apgd_"):
            if name == "apgd_appearance":
                if not batch.offsets:
                    skipped[name] = "no neighbouring frames"
                    continue
                loss = appearance_closure(model, batch, device, loss_config)
            else:
                loss = silog if name == "apgd_silog" else rmse
            res = attacks.apgd(x, loss, eps, iterations=its, restarts=restarts, generator=gen, models=mods)
            passes["forward"] += res.record.gradient_evaluations
            passes["backward"] += res.record.gradient_evaluations
        elif name == "square_rmse":
            res = attacks.square_search(x, rmse, eps, queries=queries, generator=gen, models=mods)
            passes["forward"] += res.record.forward_evaluations
        else:
            raise ValueError(f"unknown worst-case component {name!r}")
        out[name] = res.x_adv.detach()
    names = list(out)
    with torch.no_grad():
        preds = {n: predict_depth(model, out[n]) for n in names}
    passes["forward"] += len(names)
    scores = {n: score_depth(preds[n], batch.samples, protocol)[:, RMSE] for n in names}
    win = select_worst(scores)
    adv = torch.stack([out[names[w]][i] for i, w in enumerate(win)])
    pred = torch.stack([preds[names[w]][i] for i, w in enumerate(win)])
    record = {"winners": [names[w] for w in win], "component_rmse": {n: scores[n].tolist() for n in names},
              "passes": passes, "skipped": skipped,
              "iterations": its}
    return adv.cpu(), pred, record, silog
