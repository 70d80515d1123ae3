"""Where the depth-aware corruptions get the scene's depth (docs/PROTOCOLS.md §7.7).

A source is named on the card (`perturbation.params.depth`, part of the
card's identity, so cards of other sources never mix):

- ``gt/nearest-fill-v1``: the split's own GT depth. Exact and dense on the
  embedded default (its holes: the sky); sparse LiDAR on KITTI / DDAD; a
  `folder:` split's `depth/` files as they are. Holes are filled by
  **nearest-fill-v1**: every pixel without GT takes the depth of the nearest
  pixel with GT (Euclidean distance transform, ties broken by scan order:
  deterministic, no parameters), except pixels above the topmost GT of their
  column (sky, beyond the LiDAR's field of view), which take 80 m, the
  evaluation cap. Nearest rather than linear interpolation: it keeps depth
  edges, where interpolation would invent surfaces floating between a car
  and the wall behind it (and fog or focus them). Then resized to the image
  with nearest-neighbour sampling.
- ``model:NAME@SHA12/median-gt``: a fixed reference model's prediction on the
  clean image (``--corruption-depth NAME[:CHECKPOINT]``), median-scaled to
  the sample's GT where it has some. Never the model under test (circular:
  its own errors would shape the corruption); that is refused at planning.
"""
from __future__ import annotations

import threading

import cv2
import numpy as np
import torch

from ..errors import InputError

GT_SOURCE = "gt/nearest-fill-v1"
SKY_METRES = 80.0


def nearest_fill(depth: np.ndarray) -> np.ndarray:
    """nearest-fill-v1 of an HxW depth map (0 or non-finite = no value)."""
    from scipy import ndimage

    d = np.where(np.isfinite(depth), depth, 0.0).astype(np.float64)
    valid = d > 0
    if not valid.any():
        raise InputError("a sample has no valid GT depth to build the depth-aware corruptions' depth from")
    _, (ri, ci) = ndimage.distance_transform_edt(~valid, return_indices=True)
    out = d[ri, ci]
    top = np.where(valid.any(axis=0), valid.argmax(axis=0), d.shape[0])  # first row with GT, per column
    out[np.arange(d.shape[0])[:, None] < top[None, :]] = max(SKY_METRES, float(d[valid].max()))
    return out


def gt_depth(sample, size: tuple[int, int]) -> np.ndarray:
    """The sample's GT depth, filled and resized to ``size`` (H, W)."""
    if sample.depth_gt is None:
        raise InputError(f"sample {sample.id} has no GT depth: the depth-aware corruptions need a depth source "
                         "(--corruption-depth MODEL[:CHECKPOINT])")
    filled = nearest_fill(sample.depth_gt[0].double().numpy())
    h, w = size
    if filled.shape != (h, w):
        filled = cv2.resize(filled, (w, h), interpolation=cv2.INTER_NEAREST)
    return filled


# ----------------------------------------------------------------- reference models
_MODELS: dict[tuple, object] = {}
_LOCK = threading.Lock()


def parse_model_source(spec: str) -> tuple[str, str | None]:
    name, _, checkpoint = spec.partition(":")
    return name, checkpoint or None


def reference_model(locator: dict):
    """The reference depth model planning resolved (``locator``: its name and the loader's
    `Resolved` fields), opened once per process (threads share it); never trains or resolves."""
    from ..loader import Resolved, open_model

    with _LOCK:
        key = (locator["model"], locator["origin"], locator.get("checkpoint"))
        if key not in _MODELS:
            _MODELS[key], _ = open_model(locator["model"], Resolved(locator["origin"], locator.get("checkpoint")))
        return _MODELS[key]


def model_depth(batch, locator: dict) -> list[np.ndarray]:
    """The reference model's depth of each clean target, at the batch's size,
    median-scaled to the sample's GT where it has some."""
    adapter = reference_model(locator)
    h, w = batch.images.shape[-2:]
    x = torch.nn.functional.interpolate(batch.images, size=tuple(adapter.input_size), mode="bilinear",
                                        align_corners=False)
    with _LOCK, torch.no_grad():
        pred = adapter.depth(x)
    pred = torch.nn.functional.interpolate(pred, size=(h, w), mode="bilinear", align_corners=False)[:, 0]
    out = []
    for s, p in zip(batch.samples, pred.double().numpy(), strict=True):
        if s.depth_gt is not None:
            gt = cv2.resize(s.depth_gt[0].double().numpy(), (w, h), interpolation=cv2.INTER_NEAREST)
            ok = gt > 0
            if ok.any():
                p = p * (np.median(gt[ok]) / np.median(p[ok]))
        out.append(np.maximum(p, 1e-3))
    return out


def depth_maps(batch, p) -> list[np.ndarray]:
    """One dense HxW depth map in metres per target of the batch, from the
    perturbation's source (``p.params['depth']``; a model's: ``p.locators['depth_model']``)."""
    size = tuple(batch.images.shape[-2:])
    if p.params.get("depth") == GT_SOURCE:
        return [gt_depth(s, size) for s in batch.samples]
    if "depth_model" in p.locators:
        return model_depth(batch, p.locators["depth_model"])
    raise InputError(f"unknown corruption depth source {p.params.get('depth')!r}")


def resolve_source(spec: str, model_card: dict, dataset, first: int = 0) -> tuple[dict, dict]:
    """(params, locators) of the perturbations that name a run's depth source, checked before
    any compute: GT must exist on the split; a model must not be the one under test. A model
    source is resolved here, like the model under test (its demo checkpoint trained once if
    missing): the params name it by its weights, the locators say where a job opens it."""
    if spec in (None, "", "gt"):
        sample = dataset[first]
        if sample.depth_gt is None or not bool((sample.depth_gt > 0).any()):
            raise InputError("the depth-aware corruptions need depth, and this split has no GT depth "
                             f"(sample {sample.id}); use --corruption-depth MODEL[:CHECKPOINT]")
        return {"depth": GT_SOURCE}, {}
    name, checkpoint = parse_model_source(spec)
    from ..digests import weights_sha256
    from ..loader import DEMO_CHECKPOINT, open_model, resolve_weights

    # resolved and built here, before any job: a checkpoint that does not load fails now; identified by its weights
    resolved = resolve_weights(name, checkpoint or DEMO_CHECKPOINT, progress=False)
    ref, _ = open_model(name, resolved)
    sha, _ = weights_sha256(ref.modules(), getattr(ref, "fingerprint", None))
    if sha is None:
        raise InputError(f"--corruption-depth {spec}: {name} has no tensors to identify it by")
    if sha == model_card.get("weights_sha256"):
        raise InputError(f"--corruption-depth {spec}: those are the weights of the model under test "
                         f"({model_card.get('name')}, weights {sha[:12]}); its own prediction would shape the "
                         "corruption it is scored on. Name a fixed reference model (or gt)")
    with _LOCK:
        _MODELS.setdefault((name, resolved.origin, resolved.checkpoint), ref)
    return ({"depth": f"model:{name}@{sha[:12]}/median-gt"},
            {"depth_model": {"model": name, "origin": resolved.origin, "checkpoint": resolved.checkpoint}})
