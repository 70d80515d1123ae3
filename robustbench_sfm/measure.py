"""One card's measurements: perturb the samples, predict, score.

For a perturbation (clean, a corruption at a severity, an attack at an eps)
the samples are resized to the model's input size (before corrupting, as
RoboDepth does), perturbed, predicted, brought to GT size by the dataset's
protocol and scored per image (`run_perturbation`). Nothing here writes
files or knows about jobs; job.py turns the result into a card.

Randomness: every corruption draw uses a generator derived from (seed,
sample id, corruption, severity), so results do not depend on order,
batching or worker; attacks are deterministic (no random start).
Attack losses (attack_losses.py): `pgd` ascends the appearance loss with the
networks reading the perturbed target and the loss comparing clean frames;
`pgd_gt` ascends the scale-invariant log error to GT; `flip_h` / `flip_v`
descend the RMSE to the mirrored clean depth. Every attack card carries
sanity checks (non-zero gradients, determinism, loss vs noise) and effect
checks (attack_checks.py: did the prediction get worse, more than uniform
noise); failed ones are listed in its `flags`.
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

import attacks
import corruptions

from .adapter import ModelAdapter
from .attack_checks import EffectTally, failed_checks
from .attack_losses import attack_loss
from .data.sample import Sample, resize_sample
from .evaluation import mean_metrics, predict_depth, score_depth
from .losses import LossConfig
from .metrics import METRIC_NAMES, intrinsics_errors
from .suites import Perturbation
from .trajectory import TrajectoryTally

PREVIEW_IMAGES = 2  # per card: inputs and disparities saved beside it for the report


def sample_rng(seed: int, sample_id: str, perturbation: Perturbation) -> np.random.Generator:
    """The generator of one sample under one perturbation (independent of order and workers)."""
    digest = hashlib.sha256(f"{seed}|{sample_id}|{perturbation.name}|{perturbation.level}".encode()).digest()
    return np.random.default_rng(np.frombuffer(digest[:16], dtype=np.uint32))


@dataclass
class Batch:
    samples: list[Sample]
    images: torch.Tensor  # Bx3xHxW at the model input size
    offsets: tuple[int, ...]


def load_batch(dataset, idx: list[int], size) -> list[Batch]:
    """Samples at the model's input size, grouped so that all samples of a
    group have the same neighbours (the attack loss needs one shape)."""
    samples = [resize_sample(dataset[i], size) for i in idx]
    groups: dict[tuple, list[Sample]] = {}
    for s in samples:
        groups.setdefault(tuple(sorted(s.context)), []).append(s)
    return [Batch(g, torch.stack([s.image for s in g]), off) for off, g in groups.items()]


def corrupt_images(batch: Batch, p: Perturbation, seed: int, workers: int, offset: int = 0) -> torch.Tensor:
    """The batch's targets (offset 0), or their neighbours at `offset`,
    corrupted. A target is drawn from its own id; a neighbour from the
    target's id and the offset (ids of neighbours are not known to every
    dataset; trajectories use each frame as a target, so there every frame
    is drawn from its own id)."""
    if offset:
        imgs = [s.image_uint8(s.context[offset]) for s in batch.samples]
        rngs = [sample_rng(seed, f"{s.id}@{offset:+d}", p) for s in batch.samples]
    else:
        imgs = [s.image_uint8() for s in batch.samples]
        rngs = [sample_rng(seed, s.id, p) for s in batch.samples]
    out = corruptions.corrupt_batch(imgs, p.name, int(p.level), rngs=rngs, workers=workers)
    return torch.stack([torch.from_numpy(o).permute(2, 0, 1).float() / 255.0 for o in out])


def predict_intrinsics(model: ModelAdapter, batch: Batch, x: torch.Tensor, p: Perturbation, seed: int,
                       workers: int) -> torch.Tensor:
    """K from the perturbed target and its neighbour (+1 where it exists, as
    MT-SfMLearner takes K from the (target, next) pair): a corruption
    corrupts the neighbour too, an attack keeps it clean."""
    offset = max(batch.offsets)
    if p.kind == "corruption":
        src = corrupt_images(batch, p, seed, workers, offset)
    else:
        src = torch.stack([s.context[offset] for s in batch.samples])
    with torch.no_grad():
        return model.intrinsics(x.to(model.device), src.to(model.device)).cpu()


def uniform_noise(x: torch.Tensor, eps: float, generator: torch.Generator) -> torch.Tensor:
    radius = eps / 255.0
    noise = torch.rand(x.shape, generator=generator, dtype=x.dtype).to(x.device)
    return attacks.project(x + (2 * noise - 1) * radius, x, radius)


def attack_images(model: ModelAdapter, batch: Batch, p: Perturbation, device, loss_config: LossConfig,
                  protocol, seed: int, checks: dict, tally: EffectTally) -> tuple[torch.Tensor, dict, torch.Tensor]:
    """The attacked batch, its PGD record and the depth predicted from it;
    adds this batch's effect measurements to `tally` and, on the card's first
    batch, the sanity checks to `checks`."""
    x = batch.images.to(device)
    loss_fn, targeted = attack_loss(model, batch, p.name, p.params, device, loss_config, protocol)
    adv, record = attacks.pgd(x, loss_fn, p.level, step=p.params.get("step", 1.0), targeted=targeted,
                              models=model.modules())
    if not checks:  # once per card, on its first batch
        checks["nonzero_gradients"] = attacks.check_nonzero_gradients(loss_fn, x)
        checks["deterministic"] = attacks.check_deterministic(model.depth, x)
        checks["beats_random_noise"] = attacks.check_beats_random_noise(
            loss_fn, x, adv, p.level, targeted=targeted, generator=torch.Generator().manual_seed(0))
        for c in checks.values():
            c.pop("pgd_loss", None), c.pop("random_loss", None)
    ids = ",".join(s.id for s in batch.samples)
    noisy = uniform_noise(x, p.level, torch.Generator().manual_seed(
        int.from_bytes(hashlib.sha256(f"{seed}|{ids}|noise|{p.label}".encode()).digest()[:8], "little") >> 1))
    with torch.no_grad():
        tally.loss_clean += loss_fn(x).tolist()
        tally.loss_attacked += loss_fn(adv).tolist()
        tally.loss_noise += loss_fn(noisy).tolist()
        preds = {k: predict_depth(model, v) for k, v in (("clean", x), ("adv", adv), ("noise", noisy))}
    tally.prediction_change += attacks.rmse_per_sample(preds["adv"], preds["clean"]).tolist()
    if all(s.depth_gt is not None for s in batch.samples):
        rmse = METRIC_NAMES.index("rmse")
        tally.rmse_clean += score_depth(preds["clean"], batch.samples, protocol)[:, rmse].tolist()
        tally.rmse_attacked += score_depth(preds["adv"], batch.samples, protocol)[:, rmse].tolist()
        tally.rmse_noise += score_depth(preds["noise"], batch.samples, protocol)[:, rmse].tolist()
    return adv.cpu(), record.as_dict(), preds["adv"]


def run_perturbation(model: ModelAdapter, dataset, indices, p: Perturbation, *, protocol, batch_size, seed, device,
                     workers, loss_config, trajectory: Optional[str] = None, bar=None) -> dict:
    """One card's measurements: depth errors per image, K errors for a model
    that learns K, the trajectory errors when ``trajectory`` (an alignment
    mode) is given, and for attacks the iterations and checks. ``bar``: a
    progress bar advanced by images."""
    rows, iterations, checks, k_rows, tally = [], [], {}, [], EffectTally()
    traj = TrajectoryTally(model, p.kind, trajectory) if trajectory else None
    preview: dict = {}
    t0 = time.perf_counter()
    for start in range(0, len(indices), batch_size):
        chunk = []  # (sample, perturbed, clean) of this chunk, put back in dataset order for the trajectory
        for batch in load_batch(dataset, indices[start : start + batch_size], model.input_size):
            if p.kind == "attack":
                x, rec, preds = attack_images(model, batch, p, device, loss_config, protocol, seed, checks, tally)
                iterations.append(rec["iterations"])
            else:
                x = batch.images if p.kind == "clean" else corrupt_images(batch, p, seed, workers)
                preds = predict_depth(model, x)
            if not preview:  # the first images of the card, for the report's qualitative panels
                k = min(PREVIEW_IMAGES, len(x))
                preview["inputs"] = (x[:k].permute(0, 2, 3, 1).numpy() * 255).round().astype(np.uint8)
                preview["disparity"] = (1.0 / preds[:k, 0].clamp(min=1e-3)).numpy().astype(np.float16)
            if all(s.depth_gt is not None for s in batch.samples):
                rows.append(score_depth(preds, batch.samples, protocol))
            if "intrinsics" in model.capabilities and batch.offsets:
                k_rows.append((torch.stack([s.K for s in batch.samples]),
                               predict_intrinsics(model, batch, x, p, seed, workers)))
            chunk += list(zip(batch.samples, x, batch.images))
        if traj is not None:
            order = {dataset_id: i for i, dataset_id in enumerate(s.id for s, _, _ in chunk)}
            chunk.sort(key=lambda t: (t[0].sequence, t[0].frame, order[t[0].id]))
            traj.add([c[0] for c in chunk], torch.stack([c[1] for c in chunk]), torch.stack([c[2] for c in chunk]))
        if bar is not None:
            bar.update(len(chunk))
    seconds = time.perf_counter() - t0
    metrics, n = mean_metrics(rows)
    if k_rows:
        metrics.update(intrinsics_errors(torch.cat([a for a, _ in k_rows]), torch.cat([b for _, b in k_rows])))
    out = {"metrics": metrics, "n_images": n or len(indices), "seconds": seconds}
    if traj is not None:
        pose = traj.metrics()
        if pose:
            metrics.update(pose["metrics"])
            out["pose"] = pose["info"]
            preview.update(traj.preview() or {})
    out["preview"] = preview
    if iterations:
        out["attack"] = {"iterations": int(max(iterations)), "step": p.params.get("step", 1.0),
                         "eps_01": p.level / 255.0}
    if checks:
        checks.update(tally.checks(p.name))
        out["checks"] = checks
        out["flags"] = failed_checks(checks)
    return out
