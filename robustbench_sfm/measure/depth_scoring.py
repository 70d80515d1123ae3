"""Depth evaluation of an adapter on a dataset: resize to the model's input,
predict, bring the prediction to GT size with the protocol's rule, score."""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import torch

from ..adapter import ModelAdapter
from ..data.sample import Sample, resize_sample
from ..metrics import METRIC_NAMES, DepthProtocol, get_protocol, resize_depth


def protocol_of(dataset, override: str | None = None) -> DepthProtocol:
    return get_protocol(override or getattr(dataset, "protocol", "kitti_eigen"))


def predict_depth(model: ModelAdapter, images: torch.Tensor) -> torch.Tensor:
    with torch.no_grad():
        return model.depth(images.to(model.device)).float().cpu()


def batches(samples: Sequence[Sample], size: int) -> Iterable[list[Sample]]:
    for i in range(0, len(samples), size):
        yield list(samples[i : i + size])


def score_depth(preds: torch.Tensor, samples: Sequence[Sample], protocol: DepthProtocol) -> np.ndarray:
    """Per-image metric rows for predictions at network resolution."""
    rows = []
    for pred, s in zip(preds, samples, strict=True):
        if s.depth_gt is None:
            raise ValueError(f"sample {s.id} has no GT depth")
        gt = s.depth_gt[0]
        p = resize_depth(pred[None], gt.shape, protocol.resize)[0, 0]
        rows.append(protocol.per_image(gt.numpy(), p.numpy())[0])
    return np.array(rows).reshape(-1, len(METRIC_NAMES))


def evaluate_depth(model: ModelAdapter, dataset, *, protocol: str | None = None, limit: int | None = None,
                   batch_size: int = 4) -> dict[str, float]:
    """Mean of per-image Eigen metrics over (the first ``limit``) samples."""
    proto = protocol_of(dataset, protocol)
    n = len(dataset) if limit is None else min(limit, len(dataset))
    rows = []
    was_training = [m.training for m in model.modules()]
    model.eval()
    try:
        for chunk in batches(range(n), batch_size):
            samples = [resize_sample(dataset[i], model.input_size) for i in chunk]
            preds = predict_depth(model, torch.stack([s.image for s in samples]))
            rows.append(score_depth(preds, samples, proto))
    finally:
        for m, mode in zip(model.modules(), was_training, strict=True):
            m.train(mode)
    out, n = mean_metrics(rows)
    out["n_images"] = n
    return out


def mean_metrics(rows: Sequence[np.ndarray]) -> tuple[dict[str, float], int]:
    """Mean of per-image metric rows, skipping images without valid GT (NaN rows)."""
    if not rows:
        return {}, 0
    arr = np.concatenate(rows)
    valid = ~np.isnan(arr[:, 0])
    n = int(valid.sum())
    return (dict(zip(METRIC_NAMES, map(float, arr[valid].mean(axis=0)), strict=True)) if n else {}), n
